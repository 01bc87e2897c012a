//! The seeded sampler that yields one [`Batch`] per update step: a feedback batch (segment
//! pairs or K-way rankings) drawn in epochs from D_p (with subsample augmentation) and a replay
//! batch drawn with replacement from D_o (docs/algorithm.md §5.1, §5.2, §5.3 and D4).

use crate::preference::PreferenceDataset;
use crate::ranking::RankingDataset;
use crate::transitions::TransitionDataset;
use ipl_core::{Batch, IplError, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Sampler settings (the `sampler` section of a run config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerConfig {
    /// Queries (segment pairs, or rankings) per feedback batch (≥ 1 when there is feedback
    /// data).
    pub pref_batch: usize,
    /// Transitions per replay batch (≥ 1 when there is replay data).
    pub replay_batch: usize,
    /// Window length `s` cut from every segment, `2 ≤ s ≤ L`; `None` or `L` keeps the whole
    /// segment.
    #[serde(default)]
    pub subsample: Option<usize>,
    /// Constant discount γ inside preference segments, in `[0, 1]`.
    pub discount: f32,
    /// With `W`, every replay transition comes with the window of `W` steps of its trajectory
    /// that ends at it ([`ipl_core::Windows`]), for sequence reward models (NMR, PT) to read it
    /// through; `None`: no windows.
    #[serde(default)]
    pub replay_window: Option<usize>,
}

/// The position of a [`Sampler`]'s random streams and epoch, for checkpoints: a sampler rebuilt
/// from the same data, config and seed and then [`Sampler::restore`]d yields exactly the batches
/// the original would have yielded next.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerState {
    /// The preference stream, when there is preference data.
    pub preference: Option<PreferenceStreamState>,
    /// The replay stream's ChaCha word position (decimal, a `u128`), when there is replay data.
    pub replay_word_pos: Option<String>,
}

/// Where the epoch iteration over D_p stands.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreferenceStreamState {
    /// The current epoch's order of pair indices.
    pub order: Vec<usize>,
    /// Position in `order` of the next batch.
    pub cursor: usize,
    /// Epochs begun.
    pub epochs: u64,
    /// The ChaCha word position (decimal, a `u128`).
    pub word_pos: String,
}

/// The feedback dataset D_p: labelled segment pairs or K-way rankings.
#[derive(Debug, Clone, PartialEq)]
pub enum Feedback {
    /// Segment pairs with preference labels.
    Pairs(PreferenceDataset),
    /// Queries of K segments with the order a teacher gave them.
    Rankings(RankingDataset),
}

impl Feedback {
    /// Queries `N`.
    pub fn len(&self) -> usize {
        match self {
            Feedback::Pairs(p) => p.len(),
            Feedback::Rankings(r) => r.len(),
        }
    }

    /// True when empty (never, after validation).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps per segment `L`.
    pub fn segment_len(&self) -> usize {
        match self {
            Feedback::Pairs(p) => p.segment_len(),
            Feedback::Rankings(r) => r.segment_len(),
        }
    }

    /// Observation and action widths.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            Feedback::Pairs(p) => (p.obs_dim(), p.act_dim()),
            Feedback::Rankings(r) => (r.obs_dim(), r.act_dim()),
        }
    }
}

/// Epoch iteration over D_p.
#[derive(Debug, Clone)]
struct PreferenceStream {
    data: Feedback,
    /// The current epoch's order of pair indices.
    order: Vec<usize>,
    /// Position in `order` of the next batch; `order.len()` means "epoch finished".
    cursor: usize,
    /// Window length actually cut (L when not subsampling).
    window: usize,
    epochs: u64,
    rng: ChaCha8Rng,
}

/// Uniform with-replacement sampling from D_o.
#[derive(Debug, Clone)]
struct ReplayStream {
    data: TransitionDataset,
    indices: Vec<usize>,
    rng: ChaCha8Rng,
    /// `sampler.replay_window` and each row's steps into its trajectory.
    window: Option<(usize, Vec<usize>)>,
}

/// Draws batches from D_p and/or D_o, deterministically from a seed.
///
/// The preference and replay parts use separate ChaCha8 streams of the same seed, so adding or
/// removing replay data does not change the sequence of preference batches (and vice versa).
#[derive(Debug, Clone)]
pub struct Sampler {
    cfg: SamplerConfig,
    preferences: Option<PreferenceStream>,
    replay: Option<ReplayStream>,
}

/// ChaCha stream ids for the two parts of a batch.
const PREFERENCE_STREAM: u64 = 0;
const REPLAY_STREAM: u64 = 1;

fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Sampler {
    /// Validates `cfg` against the data, then builds the sampler.
    ///
    /// With no replay data (D_o = D_p) the batches carry no replay part, and the learners use
    /// the segment transitions only.
    ///
    /// Errors: [`IplError::InvalidConfig`] naming the field (`sampler.pref_batch`,
    /// `sampler.replay_batch`, `sampler.subsample`, `sampler.discount`,
    /// `sampler.replay_window`, or `sampler` when no data source is given); [`IplError::Shape`]
    /// when the two sources' observation or action widths differ.
    pub fn new(
        preferences: Option<PreferenceDataset>,
        replay: Option<TransitionDataset>,
        cfg: SamplerConfig,
        seed: u64,
    ) -> Result<Sampler> {
        Self::with_feedback(preferences.map(Feedback::Pairs), replay, cfg, seed)
    }

    /// [`Sampler::new`] for either kind of feedback: ranking data yields batches whose
    /// `rankings` part is set (`pref_batch` queries of K segments, cut to the same window).
    pub fn with_feedback(
        preferences: Option<Feedback>,
        replay: Option<TransitionDataset>,
        cfg: SamplerConfig,
        seed: u64,
    ) -> Result<Sampler> {
        if preferences.is_none() && replay.is_none() {
            return Err(IplError::config(
                "sampler",
                "needs preference data, replay data or both; got neither",
            ));
        }
        if !(0.0..=1.0).contains(&cfg.discount) {
            return Err(IplError::config(
                "sampler.discount",
                format!("must be in [0, 1], got {}", cfg.discount),
            ));
        }
        if preferences.is_some() && cfg.pref_batch == 0 {
            return Err(IplError::config(
                "sampler.pref_batch",
                "must be at least 1 when preference data is given, got 0",
            ));
        }
        if replay.is_some() && cfg.replay_batch == 0 {
            return Err(IplError::config(
                "sampler.replay_batch",
                "must be at least 1 when replay data is given, got 0",
            ));
        }
        if let Some(s) = cfg.subsample {
            // 2 is the shortest window that still holds a transition.
            let upper = preferences.as_ref().map(Feedback::segment_len);
            if s < 2 || upper.is_some_and(|l| s > l) {
                let range = upper.map_or("at least 2".to_string(), |l| {
                    format!("in 2..={l} (the segment length)")
                });
                return Err(IplError::config(
                    "sampler.subsample",
                    format!("must be {range}, got {s}"),
                ));
            }
        }
        match (cfg.replay_window, &replay) {
            (Some(0), _) => {
                return Err(IplError::config(
                    "sampler.replay_window",
                    "must be at least 1 (steps), got 0",
                ))
            }
            (Some(_), None) => {
                return Err(IplError::config(
                    "sampler.replay_window",
                    "needs replay data (D_o) to cut windows from; there is none",
                ))
            }
            _ => {}
        }
        if let (Some(p), Some(r)) = (&preferences, &replay) {
            let (o, a) = p.dims();
            if (o, a) != (r.obs_dim(), r.act_dim()) {
                return Err(IplError::shape(
                    "replay vs preference data obs/act widths",
                    format!("{o}/{a} (the preference data's)"),
                    (r.obs_dim(), r.act_dim()),
                ));
            }
        }

        let preferences = preferences.map(|data| {
            let n = data.len();
            PreferenceStream {
                window: cfg.subsample.unwrap_or(data.segment_len()),
                order: (0..n).collect(),
                // Start "at the end of an epoch" so the first batch shuffles.
                cursor: n,
                epochs: 0,
                data,
                rng: rng_for(seed, PREFERENCE_STREAM),
            }
        });
        let replay = replay.map(|data| ReplayStream {
            window: cfg.replay_window.map(|w| (w, data.steps_into_trajectory())),
            data,
            indices: Vec::with_capacity(cfg.replay_batch),
            rng: rng_for(seed, REPLAY_STREAM),
        });
        Ok(Sampler {
            cfg,
            preferences,
            replay,
        })
    }

    /// The next batch. Never fails: every check was made in [`Sampler::new`].
    pub fn next_batch(&mut self) -> Batch {
        let discount = self.cfg.discount;
        let pref_batch = self.cfg.pref_batch;
        let (mut preference, mut rankings) = (None, None);
        if let Some(p) = self.preferences.as_mut() {
            if p.cursor >= p.order.len() {
                // A new epoch: shuffling the previous order in place is as uniform as shuffling
                // the identity, and allocates nothing.
                p.order.shuffle(&mut p.rng);
                p.cursor = 0;
                p.epochs += 1;
            }
            let end = (p.cursor + pref_batch).min(p.order.len());
            let indices = &p.order[p.cursor..end];
            p.cursor = end;
            let l = p.data.segment_len();
            // One start for the whole batch, uniform over all L − s + 1 windows (docs/algorithm.md D4).
            let start = if p.window == l {
                0
            } else {
                p.rng.gen_range(0..=l - p.window)
            };
            match &p.data {
                Feedback::Pairs(d) => {
                    preference = Some(d.segments_unchecked(indices, start, p.window, discount))
                }
                Feedback::Rankings(d) => {
                    rankings = Some(d.batch_unchecked(indices, start, p.window, discount))
                }
            }
        }
        let replay_batch = self.cfg.replay_batch;
        let replay = self.replay.as_mut().map(|r| {
            let n = r.data.len();
            r.indices.clear();
            r.indices
                .extend((0..replay_batch).map(|_| r.rng.gen_range(0..n)));
            let mut t = r.data.gather_unchecked(&r.indices);
            if let Some((w, before)) = &r.window {
                t.window = Some(r.data.windows_unchecked(&r.indices, before, *w));
            }
            t
        });
        Batch {
            replay,
            preference,
            rankings,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &SamplerConfig {
        &self.cfg
    }

    /// The preference pairs, if the feedback is pairs.
    pub fn preferences(&self) -> Option<&PreferenceDataset> {
        match self.feedback()? {
            Feedback::Pairs(p) => Some(p),
            Feedback::Rankings(_) => None,
        }
    }

    /// Hands `agent` every labelled pair of the data set at once, whole segments with the
    /// sampler's discount ([`ipl_core::OfflineRL::feedback_added`]): what every training loop
    /// does before a fresh agent's first update (B-REX fits its posterior here; learners that
    /// train on the updates' batches do nothing). Nothing without pair feedback.
    pub fn hand_over_pairs(&self, agent: &mut dyn ipl_core::OfflineRL) -> Result<()> {
        let Some(data) = self.preferences() else {
            return Ok(());
        };
        let all: Vec<usize> = (0..data.len()).collect();
        let pairs = data.segments(&all, 0, data.segment_len(), self.cfg.discount)?;
        agent.feedback_added(&pairs)?;
        Ok(())
    }

    /// The feedback data, if any.
    pub fn feedback(&self) -> Option<&Feedback> {
        self.preferences.as_ref().map(|p| &p.data)
    }

    /// The replay data, if any.
    pub fn replay(&self) -> Option<&TransitionDataset> {
        self.replay.as_ref().map(|r| &r.data)
    }

    /// The streams' positions, for a checkpoint (see [`SamplerState`]).
    pub fn state(&self) -> SamplerState {
        SamplerState {
            preference: self.preferences.as_ref().map(|p| PreferenceStreamState {
                order: p.order.clone(),
                cursor: p.cursor,
                epochs: p.epochs,
                word_pos: p.rng.get_word_pos().to_string(),
            }),
            replay_word_pos: self
                .replay
                .as_ref()
                .map(|r| r.rng.get_word_pos().to_string()),
        }
    }

    /// Moves the streams to `state`, taken by [`Sampler::state`] from a sampler over the same
    /// data, config and seed.
    ///
    /// Errors: [`IplError::InvalidConfig`] (field `sampler.state`) when the state does not fit
    /// this sampler (a stream present in one and not the other, a wrong epoch length, a cursor
    /// past the end, an order that is not a permutation, a malformed word position); the
    /// sampler is unchanged then.
    pub fn restore(&mut self, state: &SamplerState) -> Result<()> {
        let bad = |why: String| IplError::config("sampler.state", why);
        let parse = |s: &str| {
            s.parse::<u128>()
                .map_err(|_| bad(format!("malformed word position {s:?}")))
        };
        let pref = match (&self.preferences, &state.preference) {
            (None, None) => None,
            (Some(p), Some(st)) => {
                let n = p.order.len();
                if st.order.len() != n {
                    return Err(bad(format!(
                        "epoch order has {} entries, the data has {n} pairs",
                        st.order.len()
                    )));
                }
                if st.cursor > n {
                    return Err(bad(format!(
                        "cursor {} is past the epoch end {n}",
                        st.cursor
                    )));
                }
                let mut seen = vec![false; n];
                for &i in &st.order {
                    if i >= n || std::mem::replace(&mut seen[i], true) {
                        return Err(bad("epoch order is not a permutation".into()));
                    }
                }
                Some(parse(&st.word_pos)?)
            }
            _ => {
                return Err(bad(
                    "preference stream present in only one of state and sampler".into(),
                ))
            }
        };
        let replay = match (&self.replay, &state.replay_word_pos) {
            (None, None) => None,
            (Some(_), Some(w)) => Some(parse(w)?),
            _ => {
                return Err(bad(
                    "replay stream present in only one of state and sampler".into(),
                ))
            }
        };
        if let (Some(p), Some(st), Some(pos)) = (&mut self.preferences, &state.preference, pref) {
            p.order.clone_from(&st.order);
            p.cursor = st.cursor;
            p.epochs = st.epochs;
            p.rng.set_word_pos(pos);
        }
        if let (Some(r), Some(pos)) = (&mut self.replay, replay) {
            r.rng.set_word_pos(pos);
        }
        Ok(())
    }

    /// Number of preference epochs begun so far (0 before the first batch or without
    /// preference data).
    pub fn epochs(&self) -> u64 {
        self.preferences.as_ref().map_or(0, |p| p.epochs)
    }
}
