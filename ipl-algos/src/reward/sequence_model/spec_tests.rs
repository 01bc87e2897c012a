//! What each sequence model's config tells the shared source ([`SequenceSpec`]), checked by
//! its effect on NMR's and PT's tiny networks: the name and label, validation at
//! construction, the segment score's scale, the training window, and the dropout rate and
//! weight decay of the training step.

use super::*;
use crate::reward::sequence::test_pairs as pairs;
use crate::reward::{NmrConfig, PtConfig, RewardSpec};

/// The models' small test configs, trained for 2 updates.
fn nmr() -> NmrConfig {
    NmrConfig {
        reward_steps: 2,
        ..crate::reward::nmr::tests::small()
    }
}

fn pt() -> PtConfig {
    PtConfig {
        reward_steps: 2,
        ..crate::reward::pt::tests::tiny()
    }
}

/// The reward over 2-wide observations and 1-wide actions (the test pairs'), seed 3.
fn model<C: SequenceSpec>(cfg: C) -> Result<SequenceReward<C>> {
    SequenceReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(3))
}

#[test]
fn names_and_labels_are_the_models() {
    assert_eq!(
        (RewardSpec::label(&nmr()), model(nmr()).unwrap().name()),
        ("NMR".into(), "nmr")
    );
    assert_eq!(
        (RewardSpec::label(&pt()), model(pt()).unwrap().name()),
        ("PT".into(), "pt")
    );
}

#[test]
fn a_config_that_does_not_validate_builds_no_model() {
    let err = model(NmrConfig { hidden: 0, ..nmr() }).unwrap_err();
    assert!(err.to_string().contains("reward.hidden"), "{err}");
    let err = model(PtConfig { heads: 3, ..pt() }).unwrap_err();
    assert!(err.to_string().contains("reward.heads"), "{err}");
}

/// `scale(T) · (Σ_t r(segment 2) − Σ_t r(segment 1))` from the network's own pass.
fn assert_logits_scaled<C: SequenceSpec>(cfg: C, scale: f32) {
    let reward = model(cfg).unwrap();
    let p = pairs(5, &[1.0, 0.0, 0.5], 0.2);
    let (sa, layout) = segment_steps(&p);
    let (b, s) = (layout.queries, layout.steps);
    let r = reward.pass(&sa, 2 * b, s).unwrap();
    let sum = |seg: usize| r[seg * s..(seg + 1) * s].iter().sum::<f32>();
    let (e, logits) = reward.pair_logits(&p).unwrap();
    assert_eq!((e, logits.len()), (1, b));
    for (q, got) in logits.iter().enumerate() {
        let want = scale * (sum(b + q) - sum(q));
        assert!(
            (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
            "{got} against {want}"
        );
    }
}

#[test]
fn nmr_scores_a_segment_by_its_sum_and_pt_by_its_mean() {
    assert_logits_scaled(nmr(), 1.0);
    assert_logits_scaled(pt(), 1.0 / 5.0);
}

/// Trains at updates 0 and 1 of a model with `reward_steps = 2`, not at update 2.
fn assert_trains_for_its_reward_steps<C: SequenceSpec>(cfg: C) {
    let mut reward = model(cfg).unwrap();
    let batch = Batch {
        preference: Some(pairs(5, &[1.0, 0.0], 0.0)),
        ..Batch::default()
    };
    for step in 0..2 {
        assert!(reward
            .update(&batch, step)
            .unwrap()
            .contains_key("reward_loss"));
    }
    assert!(reward.update(&batch, 2).unwrap().is_empty());
    assert!(reward.trained());
}

#[test]
fn both_models_train_for_their_reward_steps() {
    assert_trains_for_its_reward_steps(nmr());
    assert_trains_for_its_reward_steps(pt());
}

/// The loss of a first training step and the parameters after it.
fn first_step<C: SequenceSpec>(cfg: C) -> (f64, Vec<Vec<f32>>) {
    let mut reward = model(cfg).unwrap();
    let loss = reward.train_step(&pairs(5, &[1.0, 0.0], 0.0)).unwrap();
    (loss, reward.net().params().to_vec())
}

#[test]
fn the_configs_dropout_reaches_the_training_pass() {
    // same initial weights: only the masks can tell the losses apart
    assert_ne!(
        first_step(nmr()).0,
        first_step(NmrConfig {
            dropout: 0.3,
            ..nmr()
        })
        .0
    );
    assert_ne!(
        first_step(pt()).0,
        first_step(PtConfig {
            dropout: 0.3,
            ..pt()
        })
        .0
    );
}

#[test]
fn pts_weight_decay_reaches_the_step_and_nmrs_adam_has_none() {
    let (loss, params) = first_step(pt());
    let (decayed_loss, decayed) = first_step(PtConfig {
        weight_decay: 0.3,
        ..pt()
    });
    // the same loss before the step, other weights after it
    assert_eq!(loss, decayed_loss);
    assert_ne!(params, decayed);
    // NMR.py's optimiser is plain Adam
    assert_eq!(SequenceSpec::weight_decay(&nmr()), 0.0);
}
