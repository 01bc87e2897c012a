//! How the transitions of one update are laid out, and the D_p / D_o averaging over them.

/// Column layout of one update's transitions: `[segment 1 of every query (B·T), segment 2 of
/// every query (B·T), …, segment K of every query, replay (R)]`, with `T = S − 1` transitions per
/// segment of `S` observations (docs/algorithm.md §2.1). Pairwise preferences have `K = 2`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Layout {
    /// Number of queries `B` (segment pairs, or rankings).
    pub queries: usize,
    /// Segments per query `K` (2 for pairs).
    pub segments: usize,
    /// Transitions per segment `T`.
    pub steps: usize,
    /// Number of replay transitions `R`.
    pub replay: usize,
}

impl Layout {
    /// The layout of `pairs` segment pairs of `steps` transitions and `replay` replay rows.
    pub fn pairs(pairs: usize, steps: usize, replay: usize) -> Self {
        Self {
            queries: pairs,
            segments: 2,
            steps,
            replay,
        }
    }

    /// Transitions that come from preference segments (every segment of every query).
    pub fn pref_len(&self) -> usize {
        self.segments * self.queries * self.steps
    }

    /// The column of transition `step` of segment `segment` of query `query`.
    pub fn column(&self, query: usize, segment: usize, step: usize) -> usize {
        (segment * self.queries + query) * self.steps + step
    }

    /// One row's return of one segment, `Σ_t values[row, column(query, segment, t)]`, from a
    /// row-major `[rows, len()]` matrix of per-step rewards (a row per critic).
    pub fn segment_return(&self, values: &[f32], row: usize, query: usize, segment: usize) -> f32 {
        let n = self.len();
        (0..self.steps)
            .map(|t| values[row * n + self.column(query, segment, t)])
            .sum()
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
    /// (docs/algorithm.md §0.2: with equal segment sizes ½(mean seg1 + mean seg2) is the D_p mean).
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
        let l = Layout::pairs(2, 2, 2);
        assert_eq!(l.column(1, 1, 0), 6);
        let u = l.mean_weights(Some(0.25));
        assert_eq!(u.len(), 10);
        assert!((u[..8].iter().sum::<f32>() - 0.75).abs() < 1e-6);
        assert!((u[8..].iter().sum::<f32>() - 0.25).abs() < 1e-6);
        let plain = l.mean_weights(None);
        assert!(plain.iter().all(|v| (*v - 0.1).abs() < 1e-7));
        let no_replay = Layout { replay: 0, ..l }.mean_weights(Some(0.5));
        assert!(no_replay.iter().all(|v| (*v - 0.125).abs() < 1e-7));
    }

    #[test]
    fn a_layout_is_empty_only_without_any_transition() {
        assert!(Layout::pairs(0, 3, 0).is_empty());
        assert!(!Layout::pairs(0, 3, 1).is_empty());
        assert!(!Layout::pairs(1, 1, 0).is_empty());
    }
}
