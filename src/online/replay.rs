//! The online loop's replay buffer: every transition collected, in order, with the episode it
//! belongs to, so that query segments never cross an episode boundary.

use ipl_core::nn::{CheckpointReader, CheckpointWriter, Rng};
use ipl_core::{IplError, PreferenceBatch, Result, Transitions};
use ipl_envs::discounted_return;
use ndarray::{Array1, Array2, Array3};
use rand::Rng as _;

/// The transitions collected so far, in the order they happened (episodes are contiguous).
#[derive(Debug, Clone, Default)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    next_obs: Vec<f32>,
    reward: Vec<f32>,
    discount: Vec<f32>,
    episode: Vec<u64>,
}

impl ReplayBuffer {
    /// An empty buffer for the given widths.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            ..Self::default()
        }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Ground-truth rewards `[N]` (only the teacher reads them).
    pub fn rewards(&self) -> &[f32] {
        &self.reward
    }

    /// Episode index of every transition `[N]`.
    pub fn episodes(&self) -> &[u64] {
        &self.episode
    }

    /// Observations `[N, obs_dim]`, row-major.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Actions `[N, act_dim]`, row-major: the executed ones (policy samples clamped to the
    /// action space).
    pub fn actions(&self) -> &[f32] {
        &self.action
    }

    pub(super) fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next: &[f32],
        discount: f32,
        episode: u64,
    ) {
        self.obs.extend_from_slice(obs);
        self.action.extend_from_slice(action);
        self.next_obs.extend_from_slice(next);
        self.reward.push(reward);
        self.discount.push(discount);
        self.episode.push(episode);
    }

    /// Adds every transition to a checkpoint under `online.replay.*`.
    pub fn save(&self, w: &mut CheckpointWriter) {
        let n = self.len();
        let (o, a) = (self.obs_dim, self.act_dim);
        w.tensor("online.replay.obs", &[n, o], &self.obs);
        w.tensor("online.replay.action", &[n, a], &self.action);
        w.tensor("online.replay.next_obs", &[n, o], &self.next_obs);
        w.tensor("online.replay.reward", &[n], &self.reward);
        w.tensor("online.replay.discount", &[n], &self.discount);
        // episode ids are exact in f32 below 2^24 (16.7M episodes)
        let episode: Vec<f32> = self.episode.iter().map(|&e| e as f32).collect();
        w.tensor("online.replay.episode", &[n], &episode);
    }

    /// The buffer [`ReplayBuffer::save`] wrote, for the given widths.
    pub fn load(r: &CheckpointReader, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let n = r.tensor_any("online.replay.reward")?.1.len();
        let get = |name: &str, width: Option<usize>| -> Result<Vec<f32>> {
            let shape: Vec<usize> = std::iter::once(n).chain(width).collect();
            Ok(r.tensor(&format!("online.replay.{name}"), &shape)?.to_vec())
        };
        let episode = get("episode", None)?
            .into_iter()
            .map(|e| e as u64)
            .collect();
        Ok(Self {
            obs_dim,
            act_dim,
            obs: get("obs", Some(obs_dim))?,
            action: get("action", Some(act_dim))?,
            next_obs: get("next_obs", Some(obs_dim))?,
            reward: get("reward", None)?,
            discount: get("discount", None)?,
            episode,
        })
    }

    /// Every start `i` of a window of `len` consecutive transitions inside one episode.
    pub fn segment_starts(&self, len: usize) -> Vec<usize> {
        if len == 0 || self.len() < len {
            return Vec::new();
        }
        (0..=self.len() - len)
            .filter(|&i| self.episode[i] == self.episode[i + len - 1])
            .collect()
    }

    /// The undiscounted ground-truth return `Σ_{t<len} r_{start+t}` of a segment (what the
    /// online teacher compares).
    pub fn segment_return(&self, start: usize, len: usize) -> f64 {
        discounted_return(self.reward[start..start + len].iter().copied(), 1.0)
    }

    /// Observations and actions of the segment `[start, start + len)`.
    fn segment(&self, start: usize, len: usize) -> (&[f32], &[f32]) {
        (
            &self.obs[start * self.obs_dim..(start + len) * self.obs_dim],
            &self.action[start * self.act_dim..(start + len) * self.act_dim],
        )
    }

    /// `batch` transitions drawn uniformly with replacement.
    pub(super) fn sample(&self, rng: &mut Rng, batch: usize) -> Result<Transitions> {
        let idx: Vec<usize> = (0..batch).map(|_| rng.gen_range(0..self.len())).collect();
        let gather = |src: &[f32], d: usize| -> Result<Array2<f32>> {
            let mut v = Vec::with_capacity(batch * d);
            for &i in &idx {
                v.extend_from_slice(&src[i * d..(i + 1) * d]);
            }
            Array2::from_shape_vec((batch, d), v)
                .map_err(|e| IplError::shape("replay batch", format!("[{batch}, {d}]"), e))
        };
        Ok(Transitions {
            obs: gather(&self.obs, self.obs_dim)?,
            action: gather(&self.action, self.act_dim)?,
            next_obs: gather(&self.next_obs, self.obs_dim)?,
            discount: idx.iter().map(|&i| self.discount[i]).collect(),
            reward: Some(idx.iter().map(|&i| self.reward[i]).collect()),
            window: None,
        })
    }

    /// The segment pairs `(start_1, start_2)` as a preference batch with `labels`.
    pub(super) fn pairs(
        &self,
        pairs: &[(usize, usize)],
        len: usize,
        labels: Vec<f32>,
        discount: f32,
    ) -> Result<PreferenceBatch> {
        let b = pairs.len();
        let (mut o1, mut a1, mut o2, mut a2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &(s1, s2) in pairs {
            let (o, a) = self.segment(s1, len);
            o1.extend_from_slice(o);
            a1.extend_from_slice(a);
            let (o, a) = self.segment(s2, len);
            o2.extend_from_slice(o);
            a2.extend_from_slice(a);
        }
        let arr = |v: Vec<f32>, d: usize| {
            Array3::from_shape_vec((b, len, d), v)
                .map_err(|e| IplError::shape("query segments", format!("[{b}, {len}, {d}]"), e))
        };
        Ok(PreferenceBatch {
            obs_1: arr(o1, self.obs_dim)?,
            action_1: arr(a1, self.act_dim)?,
            obs_2: arr(o2, self.obs_dim)?,
            action_2: arr(a2, self.act_dim)?,
            label: Array1::from(labels),
            discount,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_starts_stay_inside_episodes() {
        let mut r = ReplayBuffer::new(1, 1);
        for (t, ep) in [0u64, 0, 0, 1, 1, 1, 1].iter().enumerate() {
            r.push(&[t as f32], &[0.0], t as f32, &[t as f32 + 1.0], 0.9, *ep);
        }
        assert_eq!(r.segment_starts(3), vec![0, 3, 4]);
        assert_eq!(r.segment_return(3, 3), 3.0 + 4.0 + 5.0);
        assert!(r.segment_starts(5).is_empty());
    }
}
