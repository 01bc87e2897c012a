//! The feedback dataset D_p: `N` pairs of length-`L` segments with soft labels
//! `y = P(segment 2 preferred)`.

use ipl_core::{IplError, PreferenceBatch, Result};
use ndarray::{s, Array1, Array3, ArrayView3};

/// Bound applied to actions when a feedback file is loaded: `±(1 − 1e-5)`, as the reference
/// buffer does (docs/algorithm.md §5.1), so that `atanh`-based policies never see `±1`.
pub const ACTION_CLIP: f32 = 1.0 - 1e-5;

/// Segment pairs with preference labels, validated on construction.
///
/// Invariants (checked by [`PreferenceDataset::new`]): `obs_1`, `obs_2` are `[N, L, obs_dim]`,
/// `action_1`, `action_2` are `[N, L, act_dim]`, `label` is `[N]` with values in `[0, 1]`,
/// every value is finite, `N ≥ 1` and `L ≥ 2`. Fields are private so the invariants hold for
/// the lifetime of the value.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceDataset {
    obs_1: Array3<f32>,
    action_1: Array3<f32>,
    obs_2: Array3<f32>,
    action_2: Array3<f32>,
    label: Array1<f32>,
}

/// How many labels take each of the values a human labeller can give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LabelCounts {
    /// Labels equal to 0 (segment 1 preferred).
    pub zero: usize,
    /// Labels equal to 0.5 (judged equal).
    pub half: usize,
    /// Labels equal to 1 (segment 2 preferred).
    pub one: usize,
    /// Any other value in `(0, 1)` (soft labels, e.g. from a scripted teacher).
    pub other: usize,
}

/// One broken rule, described independently of where the arrays came from, so that the
/// in-memory constructor and the file loader can report it in their own terms.
#[derive(Debug)]
pub(crate) enum Violation {
    Shape {
        field: &'static str,
        expected: String,
        got: Vec<usize>,
    },
    Value {
        field: &'static str,
        index: usize,
        reason: String,
    },
}

impl Violation {
    /// The error for arrays handed over in memory.
    fn into_error(self) -> IplError {
        match self {
            Violation::Shape {
                field,
                expected,
                got,
            } => IplError::shape(format!("preference dataset {field}"), expected, got),
            Violation::Value {
                field,
                index,
                reason,
            } => IplError::InvalidValue {
                what: format!("preference dataset {field}"),
                index,
                reason,
            },
        }
    }

    /// The field the violation is about.
    pub(crate) fn field(&self) -> &'static str {
        match self {
            Violation::Shape { field, .. } | Violation::Value { field, .. } => field,
        }
    }

    /// A one-line description without the field name (the caller adds it).
    pub(crate) fn reason(&self) -> String {
        match self {
            Violation::Shape { expected, got, .. } => {
                format!("expected shape {expected}, found {got:?}")
            }
            Violation::Value { index, reason, .. } => format!("{reason} at flat index {index}"),
        }
    }
}

/// Index (row-major, whatever the memory layout) of the first non-finite value.
fn first_non_finite<'a>(values: impl IntoIterator<Item = &'a f32>) -> Option<(usize, f32)> {
    values
        .into_iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .map(|(i, v)| (i, *v))
}

/// What a dataset with 0-wide observations or actions is told: no learner can use it (the
/// learners refuse `obs_dim`/`act_dim` 0 when they are built, in the same words).
pub(crate) const ZERO_WIDTH: &str =
    "a width ≥ 1: obs_dim and act_dim must be positive (no learner takes 0-wide observations or actions)";

/// Checks every invariant of [`PreferenceDataset`]; shared by [`PreferenceDataset::new`] and
/// the npz loader.
pub(crate) fn check_parts(
    obs_1: &Array3<f32>,
    action_1: &Array3<f32>,
    obs_2: &Array3<f32>,
    action_2: &Array3<f32>,
    label: &Array1<f32>,
) -> std::result::Result<(), Violation> {
    let (n, l, _) = obs_1.dim();
    // (holds, field, expected shape, the field's shape), checked in this order
    let shapes: [(bool, &'static str, String, &[usize]); 8] = [
        (
            n != 0,
            "obs_1",
            "[N, L, obs_dim] with N ≥ 1 pairs".into(),
            obs_1.shape(),
        ),
        (
            l >= 2,
            "obs_1",
            "[N, L, obs_dim] with L ≥ 2 (a segment needs one transition)".into(),
            obs_1.shape(),
        ),
        (
            obs_1.shape().get(2) != Some(&0),
            "obs_1",
            ZERO_WIDTH.into(),
            obs_1.shape(),
        ),
        (
            action_1.shape().get(2) != Some(&0),
            "action_1",
            ZERO_WIDTH.into(),
            action_1.shape(),
        ),
        (
            obs_2.shape() == obs_1.shape(),
            "obs_2",
            format!("[N, L, obs_dim] = {:?} (as obs_1)", obs_1.shape()),
            obs_2.shape(),
        ),
        (
            action_1.shape()[..2] == [n, l],
            "action_1",
            format!("[N, L, act_dim] = [{n}, {l}, act_dim] (N, L from obs_1)"),
            action_1.shape(),
        ),
        (
            action_2.shape() == action_1.shape(),
            "action_2",
            format!("[N, L, act_dim] = {:?} (as action_1)", action_1.shape()),
            action_2.shape(),
        ),
        (
            label.len() == n,
            "label",
            format!("[N] = [{n}]"),
            label.shape(),
        ),
    ];
    if let Some((_, field, expected, got)) = shapes.into_iter().find(|check| !check.0) {
        return Err(Violation::Shape {
            field,
            expected,
            got: got.to_vec(),
        });
    }
    for (field, values) in [
        ("obs_1", obs_1),
        ("action_1", action_1),
        ("obs_2", obs_2),
        ("action_2", action_2),
    ] {
        if let Some((index, v)) = first_non_finite(values) {
            return Err(Violation::Value {
                field,
                index,
                reason: format!("expected a finite number, found {v}"),
            });
        }
    }
    if let Some((index, y)) = label
        .iter()
        .enumerate()
        .find(|(_, y)| !(0.0..=1.0).contains(*y))
    {
        return Err(Violation::Value {
            field: "label",
            index,
            reason: format!("expected a probability in [0, 1], found {y}"),
        });
    }
    Ok(())
}

impl PreferenceDataset {
    /// Builds a dataset after checking every invariant listed on the type.
    ///
    /// Errors: [`IplError::Shape`] naming the array and the expected shape, or
    /// [`IplError::InvalidValue`] with the flat index of the first non-finite value or
    /// out-of-range label. Actions are stored as given (no clipping).
    pub fn new(
        obs_1: Array3<f32>,
        action_1: Array3<f32>,
        obs_2: Array3<f32>,
        action_2: Array3<f32>,
        label: Array1<f32>,
    ) -> Result<Self> {
        check_parts(&obs_1, &action_1, &obs_2, &action_2, &label).map_err(Violation::into_error)?;
        Ok(Self {
            obs_1,
            action_1,
            obs_2,
            action_2,
            label,
        })
    }

    /// Builds a dataset from arrays already checked with [`check_parts`].
    pub(crate) fn from_checked(
        obs_1: Array3<f32>,
        action_1: Array3<f32>,
        obs_2: Array3<f32>,
        action_2: Array3<f32>,
        label: Array1<f32>,
    ) -> Self {
        Self {
            obs_1,
            action_1,
            obs_2,
            action_2,
            label,
        }
    }

    /// Number of pairs `N` (≥ 1).
    pub fn len(&self) -> usize {
        self.obs_1.shape()[0]
    }

    /// Always false: a dataset holds at least one pair. Present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Segment length `L` (observations per segment, ≥ 2).
    pub fn segment_len(&self) -> usize {
        self.obs_1.shape()[1]
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_1.shape()[2]
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.action_1.shape()[2]
    }

    /// Observations of the first segments, `[N, L, obs_dim]`.
    pub fn obs_1(&self) -> &Array3<f32> {
        &self.obs_1
    }

    /// Actions of the first segments, `[N, L, act_dim]`.
    pub fn action_1(&self) -> &Array3<f32> {
        &self.action_1
    }

    /// Observations of the second segments, `[N, L, obs_dim]`.
    pub fn obs_2(&self) -> &Array3<f32> {
        &self.obs_2
    }

    /// Actions of the second segments, `[N, L, act_dim]`.
    pub fn action_2(&self) -> &Array3<f32> {
        &self.action_2
    }

    /// Labels `y = P(segment 2 preferred)`, `[N]`.
    pub fn label(&self) -> &Array1<f32> {
        &self.label
    }

    /// Counts of labels equal to 0, 0.5, 1 and anything else.
    pub fn label_counts(&self) -> LabelCounts {
        let mut counts = LabelCounts::default();
        for &y in &self.label {
            // Exact comparisons are intended: human labels are stored as exactly 0, 0.5 or 1.
            match y {
                0.0 => counts.zero += 1,
                0.5 => counts.half += 1,
                1.0 => counts.one += 1,
                _ => counts.other += 1,
            }
        }
        counts
    }

    /// Keeps the first `k` pairs (the reference's `capacity: K`, docs/algorithm.md §5.1).
    ///
    /// Errors with [`IplError::InvalidConfig`] on field `capacity` when `k == 0` or `k > len()`.
    pub fn with_capacity(self, k: usize) -> Result<Self> {
        let n = self.len();
        if k == 0 || k > n {
            return Err(IplError::config(
                "capacity",
                format!("must be in 1..={n} (the dataset holds {n} pairs), got {k}"),
            ));
        }
        if k == n {
            return Ok(self);
        }
        let head3 = |a: &Array3<f32>| a.slice(s![..k, .., ..]).to_owned();
        Ok(Self {
            obs_1: head3(&self.obs_1),
            action_1: head3(&self.action_1),
            obs_2: head3(&self.obs_2),
            action_2: head3(&self.action_2),
            label: self.label.slice(s![..k]).to_owned(),
        })
    }

    /// Copies the pairs `indices`, each cut to the window `[start, start + len)` on both
    /// segments, into a [`PreferenceBatch`] with constant in-segment discount `discount`.
    ///
    /// Errors ([`IplError::InvalidValue`] / [`IplError::Shape`]) when an index is out of range,
    /// `indices` is empty, the window does not fit in the segment or is shorter than 2 steps,
    /// or `discount` is outside `[0, 1]`.
    pub fn segments(
        &self,
        indices: &[usize],
        start: usize,
        len: usize,
        discount: f32,
    ) -> Result<PreferenceBatch> {
        if indices.is_empty() {
            return Err(IplError::shape(
                "preference segments indices",
                "at least one pair index",
                0,
            ));
        }
        if let Some((pos, &i)) = indices.iter().enumerate().find(|(_, &i)| i >= self.len()) {
            return Err(IplError::InvalidValue {
                what: "preference segments indices".into(),
                index: pos,
                reason: format!("pair index {i} out of range 0..{}", self.len()),
            });
        }
        let l = self.segment_len();
        if len < 2 || start.checked_add(len).is_none_or(|end| end > l) {
            return Err(IplError::shape(
                "preference segments window",
                format!("[start, start + len) inside 0..{l} with len ≥ 2"),
                (start, len),
            ));
        }
        if !(0.0..=1.0).contains(&discount) {
            return Err(IplError::InvalidValue {
                what: "preference segments discount".into(),
                index: 0,
                reason: format!("expected γ in [0, 1], got {discount}"),
            });
        }
        Ok(self.segments_unchecked(indices, start, len, discount))
    }

    /// [`Self::segments`] without the checks; the caller guarantees them.
    pub(crate) fn segments_unchecked(
        &self,
        indices: &[usize],
        start: usize,
        len: usize,
        discount: f32,
    ) -> PreferenceBatch {
        let window = start..start + len;
        let gather = |src: &Array3<f32>| {
            let mut out = Array3::zeros((indices.len(), len, src.shape()[2]));
            for (row, &i) in indices.iter().enumerate() {
                let piece: ArrayView3<f32> = src.slice(s![i..i + 1, window.clone(), ..]);
                out.slice_mut(s![row..row + 1, .., ..]).assign(&piece);
            }
            out
        };
        PreferenceBatch {
            obs_1: gather(&self.obs_1),
            action_1: gather(&self.action_1),
            obs_2: gather(&self.obs_2),
            action_2: gather(&self.action_2),
            label: indices.iter().map(|&i| self.label[i]).collect(),
            discount,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{array, Array};

    fn parts(n: usize, l: usize) -> (Array3<f32>, Array3<f32>, Array3<f32>, Array3<f32>) {
        let obs = Array::from_shape_fn((n, l, 3), |(i, t, k)| (i * 100 + t * 10 + k) as f32);
        let act = Array::from_shape_fn((n, l, 2), |(i, t, k)| -((i * 100 + t * 10 + k) as f32));
        (obs.clone(), act.clone(), obs + 0.5, act - 0.5)
    }

    #[test]
    fn constructor_rejects_each_broken_rule() {
        let (o1, a1, o2, a2) = parts(3, 4);
        let y = array![0.0, 0.5, 1.0];
        assert!(
            PreferenceDataset::new(o1.clone(), a1.clone(), o2.clone(), a2.clone(), y.clone())
                .is_ok()
        );

        let bad_label = array![0.0, 1.5, 1.0];
        let err = PreferenceDataset::new(o1.clone(), a1.clone(), o2.clone(), a2.clone(), bad_label)
            .unwrap_err();
        assert!(
            matches!(&err, IplError::InvalidValue { what, index: 1, .. } if what.contains("label")),
            "{err}"
        );

        let mut nan = o2.clone();
        nan[[1, 2, 0]] = f32::NAN;
        let err =
            PreferenceDataset::new(o1.clone(), a1.clone(), nan, a2.clone(), y.clone()).unwrap_err();
        // Flat index of [1, 2, 0] in [3, 4, 3] is 1·12 + 2·3 + 0 = 18.
        assert!(
            matches!(&err, IplError::InvalidValue { what, index: 18, .. } if what.contains("obs_2")),
            "{err}"
        );

        let err = PreferenceDataset::new(o1.clone(), a1.clone(), o2.clone(), a2, array![0.0, 1.0])
            .unwrap_err();
        assert!(
            matches!(&err, IplError::Shape { what, .. } if what.contains("label")),
            "{err}"
        );

        let (s1, sa1, s2, sa2) = parts(3, 1);
        let err = PreferenceDataset::new(s1, sa1, s2, sa2, y).unwrap_err();
        assert!(err.to_string().contains("L ≥ 2"), "{err}");
    }

    #[test]
    fn label_counts_and_capacity() {
        let (o1, a1, o2, a2) = parts(5, 4);
        let d = PreferenceDataset::new(o1, a1, o2, a2, array![0.0, 0.5, 1.0, 1.0, 0.25]).unwrap();
        assert_eq!(
            d.label_counts(),
            LabelCounts {
                zero: 1,
                half: 1,
                one: 2,
                other: 1
            }
        );
        let head = d.clone().with_capacity(2).unwrap();
        assert_eq!(head.len(), 2);
        assert_eq!(head.label(), &array![0.0, 0.5]);
        assert_eq!(head.obs_2(), &d.obs_2().slice(s![..2, .., ..]).to_owned());
        assert_eq!(
            head.action_1(),
            &d.action_1().slice(s![..2, .., ..]).to_owned()
        );

        for k in [0, 6] {
            let err = d.clone().with_capacity(k).unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, IplError::InvalidConfig { .. }), "{msg}");
            assert!(
                msg.contains(&format!("got {k}")) && msg.contains("5 pairs"),
                "{msg}"
            );
        }
    }

    #[test]
    fn segments_cut_the_window_and_check_arguments() {
        let (o1, a1, o2, a2) = parts(4, 6);
        let d = PreferenceDataset::new(o1, a1, o2, a2, array![0.0, 0.5, 1.0, 1.0]).unwrap();
        let b = d.segments(&[3, 1], 2, 3, 0.9).unwrap();
        b.validate().unwrap();
        assert_eq!(b.obs_1.shape(), &[2, 3, 3]);
        assert_eq!(
            b.obs_1.slice(s![0, .., ..]),
            d.obs_1().slice(s![3, 2..5, ..])
        );
        assert_eq!(
            b.action_2.slice(s![1, .., ..]),
            d.action_2().slice(s![1, 2..5, ..])
        );
        assert_eq!(b.label, array![1.0, 0.5]);
        assert!(d.segments(&[4], 0, 2, 0.9).is_err());
        assert!(d.segments(&[0], 5, 2, 0.9).is_err());
        assert!(d.segments(&[0], 0, 1, 0.9).is_err());
        assert!(d.segments(&[], 0, 2, 0.9).is_err());
        assert!(d.segments(&[0], 0, 2, 1.5).is_err());
    }
}
