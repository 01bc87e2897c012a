//! Every shipped preset against the paper (docs/algorithm.md §7, §8.1): parameter counts of the
//! built agent, and the hyper-parameters a comparison of methods must share, so a preset cannot
//! drift from the paper silently.

mod common;

use common::tomls;
use ipl::algos::LearnerConfig;
use ipl::core::nn::ActorKind;
use ipl::core::AgentInit;
use ipl::experiment::config::{self, RunConfig};
use std::path::{Path, PathBuf};

/// Every run preset (not the sweeps), parsed without building its evaluation simulator (the
/// default build has none).
fn presets() -> Vec<(PathBuf, RunConfig)> {
    let mut files = Vec::new();
    tomls(Path::new("configs"), &mut files);
    files.sort();
    files
        .into_iter()
        .filter(|f| !f.starts_with("configs/sweeps"))
        .map(|f| {
            let cfg = config::load(&f, &["eval.env=\"none\"".to_string()])
                .unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
            (f, cfg)
        })
        .collect()
}

/// The data set's name of an offline preset (`data.env`).
fn data_env(cfg: &RunConfig) -> Option<&str> {
    cfg.data
        .online()
        .is_none()
        .then(|| cfg.data.env_name())
        .flatten()
}

/// (obs, act) of a data set: D4RL hopper 11/3, walker2d 17/6; robomimic lift 49/7, can 53/7
/// (the robomimic low-dimensional layout); MetaWorld 39/4.
fn dims(env: &str) -> (usize, usize) {
    if env.starts_with("hopper") {
        (11, 3)
    } else if env.starts_with("walker2d") {
        (17, 6)
    } else if env.starts_with("robomimic-lift") {
        (49, 7)
    } else if env.starts_with("robomimic-can") {
        (53, 7)
    } else if env.starts_with("metaworld") {
        (39, 4)
    } else {
        panic!("no dims for {env}")
    }
}

/// The paper's parameter counts (docs/algorithm.md §8.1) by (data set family, preset file).
fn expected_params(env: &str, file: &str) -> usize {
    let family = env.split('-').next().unwrap_or(env);
    let family = if env.starts_with("robomimic") {
        env.split('-').nth(1).unwrap_or(env)
    } else {
        family
    };
    match (family, file) {
        ("hopper", "ipl_iql.toml" | "oracle_iql.toml") => 278_537,
        ("hopper", "mr_iql.toml") => 348_426,
        ("walker2d", "ipl_iql.toml" | "oracle_iql.toml") => 286_991,
        ("walker2d", "mr_iql.toml") => 359_184,
        ("lift", "ipl_iql.toml" | "oracle_iql.toml") => 320_529,
        ("lift", "mr_iql.toml") => 401_170,
        ("can", "ipl_iql.toml" | "oracle_iql.toml") => 324_625,
        ("can", "mr_iql.toml") => 406_290,
        // NMR: the IQL networks and the LSTM reward network, 230 209 for hopper's 14 inputs
        // (the paper's 508 746 in all); its first layer has 256 weights per further input
        ("hopper" | "walker2d" | "lift" | "can", "nmr_iql.toml") => {
            let (obs, act) = dims(env);
            expected_params(env, "oracle_iql.toml") + 230_209 + (obs + act - 14) * 256
        }
        // PT: the IQL networks and the transformer, 2 663 681 for hopper (the paper's 2 942 218
        // in all); its two input layers have 256 weights per further input
        ("hopper" | "walker2d" | "lift" | "can", "pt_iql.toml") => {
            let (obs, act) = dims(env);
            expected_params(env, "oracle_iql.toml") + 2_663_681 + (obs + act - 14) * 256
        }
        // B-REX: the IQL networks and its 64 posterior-mean weights (the paper gives no count)
        ("hopper" | "walker2d" | "lift" | "can", "brex_iql.toml") => {
            expected_params(env, "oracle_iql.toml") + 64
        }
        ("metaworld", "ipl_iql.toml") => 571_147,
        ("metaworld", "mr_iql.toml") => 714_252,
        ("metaworld", "ipl_iql_64.toml") => 27_851,
        ("metaworld", "mr_iql_64.toml") => 34_892,
        ("metaworld", "mr_iql_35.toml") => 14_012,
        ("metaworld", "ipl_awac_64.toml") => 14_025,
        other => panic!("no expected count for {other:?}"),
    }
}

#[test]
fn every_paper_preset_has_the_papers_parameter_count() {
    let mut checked = 0;
    for (path, cfg) in presets() {
        let Some(env) = data_env(&cfg) else { continue };
        // The labels-only variants (D_o = D_p) and the ablations (no augmentation, λ = 0)
        // have the networks of their full preset.
        let file = path.file_name().unwrap().to_str().unwrap();
        let file = &file
            .replace("_labels_only", "")
            .replace("_no_aug", "")
            .replace("_lambda0", "")
            .replace("_logit_l2", "")
            .replace("_slow_target", "")
            .replace("ipl_xql", "ipl_iql");
        let (obs, act) = dims(env);
        let agent = cfg
            .method
            .build(AgentInit {
                obs_dim: obs,
                act_dim: act,
                seed: 0,
            })
            .unwrap();
        assert_eq!(
            agent.num_params(),
            expected_params(env, file),
            "{}",
            path.display()
        );
        checked += 1;
    }
    // 12 D4RL (+ 4 B-REX, 8 NMR and PT, 5 labels-only with NMR and PT, 2 IPL-XQL, 3
    // labels-only ablations, 1 logit L2, 1 slow target) + 12 robomimic (+ 4 B-REX, 8 NMR and PT,
    // 5 labels-only with NMR and PT, 2 IPL-XQL, 3 lift labels-only ablations, 1 logit L2, 1 slow
    // target) + 40 MetaWorld + 20 parameter-efficiency presets.
    assert_eq!(checked, 132);
}

#[test]
fn sequence_reward_presets_read_d_o_through_windows_of_the_query_length() {
    let mut checked = 0;
    for (path, cfg) in presets() {
        let label = cfg.label();
        if !(label.starts_with("NMR") || label.starts_with("PT")) {
            continue;
        }
        let s = &cfg.sampler;
        // whole segments (the window of the query length), and D_o read through it
        match s.replay_batch {
            0 => assert_eq!(s.replay_window, None, "{}", path.display()),
            _ => {
                assert_eq!(s.replay_window, s.subsample, "{}", path.display());
                assert!(s.subsample.is_some_and(|w| w == 50 || w == 100));
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 16);
}

/// A field of the backend's table, as written in the config (`name`, `beta`, …).
fn backend_field(cfg: &RunConfig, key: &str) -> Option<toml::Value> {
    let table = toml::Value::try_from(&cfg.method.backend).unwrap();
    table.get(key).cloned()
}

fn backend_f32(cfg: &RunConfig, key: &str) -> Option<f32> {
    backend_field(cfg, key)
        .and_then(|v| v.as_float())
        .map(|v| v as f32)
}

#[test]
fn methods_compared_in_one_table_share_their_backend_hyper_parameters() {
    for (path, cfg) in presets() {
        let Some(env) = data_env(&cfg) else { continue };
        let name = cfg.method.backend.typetag_name();
        assert!(
            matches!(name, "iql" | "awac" | "xql"),
            "{}: backend {name}",
            path.display()
        );
        let awac = name == "awac";
        if name == "xql" {
            // The paper's XQL temperatures: α 2 locomotion, 5 robomimic; z clipped at 7.
            let want = if env.starts_with("robomimic") {
                5.0
            } else {
                2.0
            };
            assert_eq!(
                backend_f32(&cfg, "alpha"),
                Some(want),
                "{}: α",
                path.display()
            );
            assert_eq!(backend_f32(&cfg, "max_z"), Some(7.0), "{}", path.display());
        }
        let beta = backend_f32(&cfg, "beta").unwrap_or(f32::NAN);
        let tau = backend_f32(&cfg, "expectile").unwrap_or(f32::NAN);
        // Paper Table 5 (docs/algorithm.md §7.2): τ 0.7 everywhere; β 3 locomotion, 0.5
        // robomimic, 4 MetaWorld, for every method.
        let want_beta = if env.starts_with("metaworld") {
            4.0
        } else if env.starts_with("robomimic") {
            0.5
        } else {
            3.0
        };
        if name != "xql" {
            assert_eq!(beta, want_beta, "{}: β", path.display());
        }
        if !tau.is_nan() {
            assert_eq!(tau, 0.7, "{}: expectile", path.display());
        }
        let network = cfg.method.learner.network();
        // The authors' robomimic actor has dropout 0.1 (docs/algorithm.md D11e); no other does.
        let want_dropout = if env.starts_with("robomimic") {
            0.1
        } else {
            0.0
        };
        assert_eq!(
            network.actor_dropout,
            want_dropout,
            "{}: dropout",
            path.display()
        );
        if let LearnerConfig::Ipl { ipl, .. } = &cfg.method.learner {
            // The paper's λ = 0 ablation: no regulariser and no clipping (its bound is infinite).
            if path.to_string_lossy().ends_with("_lambda0.toml") {
                assert_eq!((ipl.lambda, ipl.target_clipping), (0.0, false));
                continue;
            }
            // Target clipping: on for locomotion and robomimic, off for MetaWorld, and never for
            // AWAC (the authors' AWAC does not clip; docs/algorithm.md D7, D11b).
            let want_clip = !awac && !env.starts_with("metaworld");
            assert_eq!(
                ipl.target_clipping,
                want_clip,
                "{}: target clipping",
                path.display()
            );
            // λ: 0.5 (paper; the authors' MetaWorld code has 3), robomimic 4.
            let want_lambda = if env.starts_with("robomimic") {
                4.0
            } else {
                0.5
            };
            assert_eq!(ipl.lambda, want_lambda, "{}: λ", path.display());
        }
    }
}

#[test]
fn online_metaworld_presets_follow_the_papers_online_setting() {
    let mut checked = 0;
    for (path, cfg) in presets() {
        if cfg.data.online().is_none() {
            continue;
        }
        if !cfg
            .data
            .env_name()
            .is_some_and(|e| e.starts_with("metaworld/"))
        {
            continue;
        }
        // docs/algorithm.md §7.3: feedback every 5,000 steps, 20,000 queries in all
        let o = cfg.online(0).unwrap();
        let p = path.display();
        assert_eq!(
            (
                o.total_steps,
                o.schedule.random_steps,
                o.schedule.feedback_every,
                o.schedule.max_feedback
            ),
            (1_000_000, 10_000, 5_000, 20_000),
            "{p}"
        );
        assert_eq!(
            (
                o.schedule.segment_len,
                o.sampler.subsample,
                o.sampler.replay_batch,
                o.sampler.pref_batch
            ),
            (25, Some(13), 256, 32),
            "{p}"
        );
        assert_eq!(
            (o.sampler.discount, o.schedule.updates_per_step),
            (0.99, 1),
            "{p}"
        );
        assert_eq!(
            (cfg.train.eval_every, cfg.train.eval_episodes),
            (10_000, 25),
            "{p}"
        );
        assert_eq!(cfg.method.learner.network().hidden, vec![256; 3], "{p}");
        assert_eq!(cfg.method.backend.typetag_name(), "sac", "{p}");
        assert_eq!(backend_f32(&cfg, "init_alpha"), Some(0.1), "{p}");
        // the authors' online actor: squashed, state-dependent σ (docs/algorithm.md §3.4)
        assert_eq!(
            cfg.method.learner.network().actor,
            ActorKind::Squashed,
            "{p}"
        );
        // [256]³ networks on MetaWorld's 39/4: the actor 39·256+256 + 2·(256·256+256) + 256·8+8
        // = 143 880 (μ and ℓ from one head); a critic 43·256+256 + 2·65 792 + 257 = 143 105,
        // three for IPL-SAC, two for PEBBLE plus a 3-member reward ensemble of the critic's
        // shape; and log α
        let agent = cfg
            .method
            .build(AgentInit {
                obs_dim: 39,
                act_dim: 4,
                seed: 0,
            })
            .unwrap();
        let want = match cfg.method.learner {
            LearnerConfig::Ipl { .. } => 143_880 + 3 * 143_105 + 1,
            _ => 143_880 + 2 * 143_105 + 3 * 143_105 + 1,
        };
        assert_eq!(agent.num_params(), want, "{p}");
        checked += 1;
    }
    // IPL-SAC and PEBBLE on button-press and drawer-open
    assert_eq!(checked, 4);
}

#[test]
fn the_deprecated_regulariser_weight_key_reads_as_the_regularizer_table() {
    let text = std::fs::read_to_string("configs/builtin/ipl_iql.toml").unwrap();
    let new = config::parse(
        &text,
        &["method.learner.regularizer={ name = \"l2\", replay_weight = 0.25 }".into()],
    )
    .unwrap();
    let old = config::parse(&text, &["method.learner.chi2_replay_weight=0.25".into()]).unwrap();
    assert_eq!(old, new);
    // in a file's own text too (an older run directory's config.toml), written back the new way
    let mut table: toml::Table = toml::from_str(&text).unwrap();
    let learner = table["method"]["learner"].as_table().unwrap().clone();
    let mut learner = learner;
    learner.remove("regularizer");
    learner.insert("chi2_replay_weight".into(), 0.25.into());
    table["method"]
        .as_table_mut()
        .unwrap()
        .insert("learner".into(), learner.into());
    let old_text = toml::to_string(&table).unwrap();
    let from_file = config::parse(&old_text, &[]).unwrap();
    assert_eq!(from_file, new);
    let rewritten = from_file.to_toml().unwrap();
    assert!(!rewritten.contains("chi2_replay_weight"), "{rewritten}");
    assert!(rewritten.contains("replay_weight = 0.25"), "{rewritten}");
    // both spellings at once are refused, naming the new one
    let err = config::parse(&text, &["method.learner.chi2_replay_weight=0.25".into()])
        .and_then(|_| {
            config::parse(
                &old_text,
                &["method.learner.regularizer={ name = \"l2\" }".into()],
            )
        })
        .unwrap_err();
    let msg = format!("{err:#}");
    for named in ["chi2_replay_weight", "replay_weight = 0.25"] {
        assert!(msg.contains(named), "{named} in {msg}");
    }
}
