//! How the transitions of one update are laid out, and the D_p / D_o averaging over them.

/// Column layout of one update's transitions: `[segment 1 of every pair (B·T), segment 2 of
/// every pair (B·T), replay (R)]`, with `T = S − 1` transitions per segment of `S` observations
/// (IPL-REFERENCE §2.1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Layout {
    /// Number of segment pairs `B`.
    pub pairs: usize,
    /// Transitions per segment `T`.
    pub steps: usize,
    /// Number of replay transitions `R`.
    pub replay: usize,
}

impl Layout {
    /// Transitions that come from preference segments (both segments of every pair).
    pub fn pref_len(&self) -> usize {
        2 * self.pairs * self.steps
    }

    /// All transitions.
    pub fn len(&self) -> usize {
        self.pref_len() + self.replay
    }

    /// True when the layout holds no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Coefficients `u` with `Σ u_i x_i = (1 − w)·mean(x over D_p) + w·mean(x over D_o)` when a
    /// replay weight `w` is given and there are replay transitions, else `mean(x)`
    /// (IPL-REFERENCE §2.2: with equal segment sizes ½(mean seg1 + mean seg2) is the D_p mean).
    pub fn mean_weights(&self, replay_weight: Option<f32>) -> Vec<f32> {
        let (np, nr) = (self.pref_len(), self.replay);
        match replay_weight {
            Some(w) if nr > 0 && np > 0 => {
                let mut u = vec![(1.0 - w) / np as f32; np];
                u.extend(std::iter::repeat_n(w / nr as f32, nr));
                u
            }
            _ => vec![1.0 / (np + nr) as f32; np + nr],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_weights_split_the_mass_between_sources() {
        let l = Layout {
            pairs: 2,
            steps: 2,
            replay: 2,
        };
        let u = l.mean_weights(Some(0.25));
        assert_eq!(u.len(), 10);
        assert!((u[..8].iter().sum::<f32>() - 0.75).abs() < 1e-6);
        assert!((u[8..].iter().sum::<f32>() - 0.25).abs() < 1e-6);
        let plain = l.mean_weights(None);
        assert!(plain.iter().all(|v| (*v - 0.1).abs() < 1e-7));
        let no_replay = Layout { replay: 0, ..l }.mean_weights(Some(0.5));
        assert!(no_replay.iter().all(|v| (*v - 0.125).abs() < 1e-7));
    }
}
