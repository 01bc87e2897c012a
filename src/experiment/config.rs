//! Run configs: one TOML file selects the method, the data, the sampler and the schedule; a run
//! is a pure function of (config, seed). `--set key.path=value` overrides any field, and unknown
//! keys are refused with the nearest valid key suggested.

pub use super::source::DataConfig;
use crate::online::OnlineConfig;
use anyhow::{anyhow, bail, Context, Result};
use ipl_algos::MethodConfig;
use ipl_data::SamplerConfig;
use ipl_envs::registry::{check_built, default_task_for_data, parse_task, TASK_NAMES};
use ipl_envs::EvalTask;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A whole run: method × data × sampler × schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// A name for reports and plots (default: the method's label, e.g. `IPL-IQL`).
    #[serde(default)]
    pub name: Option<String>,
    /// The learner × backend.
    pub method: MethodConfig,
    /// Where D_p and D_o come from.
    pub data: DataConfig,
    /// Batch sizes, subsample window, segment discount.
    pub sampler: SamplerConfig,
    /// Steps, logging, evaluation, seed.
    #[serde(default)]
    pub train: TrainConfig,
    /// Where runs are evaluated.
    #[serde(default)]
    pub eval: EvalConfig,
    /// The environment by registered name and fields ([`ipl_envs::EnvSpec`]: `[env] name =
    /// "mujoco", task = "hopper"`, or a plugin's simulator): evaluated in, and trained in by
    /// an online run. Unset: the short name `eval.env` or `data.env` gives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env: Option<EvalTask>,
}

/// The evaluation task (docs/algorithm.md §6: deterministic actions, `train.eval_episodes`
/// episodes with the same episode seeds at every evaluation of a run).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// The task by name ([`ipl_envs::registry::TASK_NAMES`]: `builtin`, `hopper-v5`,
    /// `metaworld/drawer-open`, `robosuite/lift`, …), or `none` to train without evaluating.
    /// Unset: the built-in task for built-in data, else the simulator of `data.env`.
    pub env: Option<String>,
    /// robosuite only: steps before an episode is cut off (default 1000, robosuite's).
    pub horizon: Option<usize>,
    /// Environment copies stepped in lockstep, one batched actor forward per step for all of
    /// them (default: every episode at once).
    pub lanes: Option<usize>,
}

impl RunConfig {
    /// The online loop's config of an online run (`None` for offline data): the schedule,
    /// `train`'s steps and evaluations, `sampler`'s batches, and evaluation seeds from
    /// `eval_seed` (the same start states as offline runs).
    pub fn online(&self, eval_seed: u64) -> Option<OnlineConfig> {
        let o = self.data.online()?;
        let t = &self.train;
        Some(OnlineConfig {
            total_steps: t.steps,
            schedule: o.clone(),
            sampler: self.sampler.clone(),
            eval_every: Some(t.eval_every),
            eval_episodes: t.eval_episodes,
            eval_seed,
        })
    }
}

/// The schedule (docs/algorithm.md D3: step ids 0..steps−1; evaluation after step 0, at every multiple
/// of `eval_every`, and after the last step).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Gradient updates.
    pub steps: u64,
    /// Average metrics over this many updates per CSV/TensorBoard row.
    pub log_every: u64,
    /// Evaluate (and write `last`) every this many updates.
    pub eval_every: u64,
    /// Deterministic evaluation episodes.
    pub eval_episodes: usize,
    /// Seed of data generation, networks and sampling (`--seed` overrides it).
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 1_000_000,
            log_every: 500,
            eval_every: 5000,
            eval_episodes: 10,
            seed: 1,
        }
    }
}

impl RunConfig {
    /// The label runs are grouped by in reports and plots.
    pub fn label(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.method.label())
    }

    /// The evaluation task, resolved from `eval.env`, the `[env]` table or the data, and
    /// checked against the simulators this binary was built with; `None` when the run is not
    /// evaluated (`eval.env = "none"`, or file data whose `data.env` names no known simulator).
    pub fn eval_task(&self) -> Result<Option<EvalTask>> {
        if let Some(name) = &self.eval.env {
            return match name.as_str() {
                "none" => Ok(None),
                name => self.named_task(name).map(Some),
            };
        }
        if self.env.is_some() {
            return self.train_env().map(Some);
        }
        if self.data.online().is_some() {
            return self.train_env().map(Some);
        }
        if let Some(task) = self.data.own_task() {
            return Ok(Some(task));
        }
        match self.data.env_name().and_then(default_task_for_data) {
            Some(name) => self.named_task(&name).map(Some),
            None => Ok(None),
        }
    }

    /// The environment of an online run (or of the `[env]` table): the table, else the short
    /// name in `data.env`.
    pub fn train_env(&self) -> Result<EvalTask> {
        if let Some(task) = &self.env {
            check_built(task, &task.name())?;
            return Ok(task.clone());
        }
        match (self.data.online(), self.data.env_name()) {
            (Some(_), Some(name)) => self.named_task(name),
            _ => bail!(
                "no environment: give an `[env]` table (`name = \"…\"` and its fields) or, for \
                 an online run, `data.env = \"<task>\"` ({TASK_NAMES})"
            ),
        }
    }

    /// The task a short name stands for; `builtin` with built-in data is the data's own task.
    fn named_task(&self, name: &str) -> Result<EvalTask> {
        match self.data.own_task() {
            Some(task) if name == "builtin" => Ok(task),
            _ => Ok(parse_task(name, self.eval.horizon)?),
        }
    }

    /// Checks what serde cannot: positive frequencies and episode counts.
    pub fn validate(&self) -> Result<()> {
        let t = &self.train;
        for (v, k) in [
            (t.steps, "train.steps"),
            (t.log_every, "train.log_every"),
            (t.eval_every, "train.eval_every"),
            (t.eval_episodes as u64, "train.eval_episodes"),
        ] {
            if v == 0 {
                bail!("invalid config: {k} must be at least 1");
            }
        }
        if self.eval.lanes == Some(0) {
            bail!("invalid config: eval.lanes must be at least 1");
        }
        if let Some(online) = self.online(0) {
            online.validate().context(
                "an online run's loop (`online.x` is data.online.x, or sampler.x, or train.x)",
            )?;
        }
        Ok(())
    }

    /// The resolved config as TOML (what a run directory records).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).context("serialising the config")
    }
}

/// Reads `path`, applies `overrides` (`key.path=value`, the value parsed as TOML, else taken as
/// a string) and parses the result strictly.
pub fn load(path: &Path, overrides: &[String]) -> Result<RunConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading config {}", path.display()))?;
    parse(&text, overrides).with_context(|| format!("config {}", path.display()))
}

/// [`load`] on a string. Errors point into `text` itself (line, column and snippet) when the
/// text alone has them; an error that only the overrides bring in names the overrides.
pub fn parse(text: &str, overrides: &[String]) -> Result<RunConfig> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| anyhow!("{e}"))?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    let deprecated = rewrite_deprecated(&mut table)?;
    for warning in &deprecated {
        eprintln!("warning: {warning}");
    }
    if overrides.is_empty() && deprecated.is_empty() {
        let cfg: RunConfig = toml::from_str(text).map_err(|e| in_text(text, &e))?;
        cfg.validate()?;
        return Ok(cfg);
    }
    let cfg: RunConfig = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| {
            // the same error in the user's own text, where it has a position to show
            match toml::from_str::<RunConfig>(text) {
                Err(own) if own.message() == e.message() => in_text(text, &own),
                _ => anyhow!(
                    "{} (with the overrides --set {})",
                    suggest(e.message()),
                    overrides.join(" --set ")
                ),
            }
        })?;
    cfg.validate()?;
    Ok(cfg)
}

/// Rewrites the keys an earlier ipl read into their one spelling now, returning a warning for
/// each that names the new key: `method.learner.chi2_replay_weight = w` (the L2 regulariser's
/// D_o weight) is `method.learner.regularizer = { name = "l2", replay_weight = w }`.
fn rewrite_deprecated(table: &mut toml::Table) -> Result<Vec<String>> {
    let learner = table
        .get_mut("method")
        .and_then(|m| m.get_mut("learner"))
        .and_then(toml::Value::as_table_mut);
    let Some(learner) = learner else {
        return Ok(Vec::new());
    };
    let Some(weight) = learner.remove("chi2_replay_weight") else {
        return Ok(Vec::new());
    };
    let new = format!("regularizer = {{ name = \"l2\", replay_weight = {weight} }}");
    if learner.contains_key("regularizer") {
        bail!(
            "method.learner: `chi2_replay_weight` (deprecated) and `regularizer` are both set; \
             give the weight once, in the regulariser's table: `{new}`"
        );
    }
    let mut l2 = toml::Table::new();
    l2.insert("name".into(), "l2".into());
    l2.insert("replay_weight".into(), weight);
    learner.insert("regularizer".into(), l2.into());
    Ok(vec![format!(
        "`method.learner.chi2_replay_weight` is deprecated: write `{new}` in [method.learner]"
    )])
}

/// An error of the user's own `text`: TOML's message with its position and the nearest valid
/// name, and for an unknown key the line it is on (inside a learner or backend table TOML can
/// only point at the table's header: serde reads tagged tables whole).
fn in_text(text: &str, e: &toml::de::Error) -> anyhow::Error {
    let msg = suggest(&e.to_string());
    let key = e
        .message()
        .split("unknown field `")
        .nth(1)
        .and_then(|r| r.split('`').next());
    let lines: Vec<(usize, &str)> = key
        .map(|key| {
            text.lines()
                .enumerate()
                .filter(|(_, l)| {
                    let l = l.trim_start();
                    l.strip_prefix(key)
                        .is_some_and(|rest| rest.trim_start().starts_with('='))
                })
                .collect()
        })
        .unwrap_or_default();
    match (key, lines.as_slice()) {
        (Some(key), [(n, line)]) => {
            anyhow!(
                "{msg}\nthe key `{key}` is on line {}: {}",
                n + 1,
                line.trim()
            )
        }
        _ => anyhow!("{msg}"),
    }
}

/// Sets `key.path=value` in `table`, creating tables on the way.
pub fn apply_override(table: &mut toml::Table, spec: &str) -> Result<()> {
    let (key, value) = spec
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {spec:?}: expected key.path=value"))?;
    let key = key.trim();
    let value = parse_value(value.trim()).with_context(|| format!("--set {spec:?}"))?;
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set {spec:?}: empty key segment");
    }
    let mut t = table;
    for (i, p) in parts.iter().enumerate() {
        if i + 1 == parts.len() {
            t.insert(p.to_string(), value);
            return Ok(());
        }
        let entry = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {spec:?}: {} is not a table", parts[..=i].join(".")))?;
    }
    unreachable!("a key has at least one segment")
}

/// A TOML value (`3`, `[64, 64]`, `true`, `"x"`, `{ a = 1 }`), or a bare word taken as a string
/// (`data.preferences=data/p.npz`). Text with TOML's brackets, braces, commas or quotes that does
/// not parse (`[64,`) is an error, not silently a string.
fn parse_value(v: &str) -> Result<toml::Value> {
    match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) => Ok(t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(v.to_string()))),
        Err(e) if v.contains(['[', ']', '{', '}', ',', '"', '\'', '=']) => {
            bail!(
                "the value {v:?} is not valid TOML ({}); quote it to pass a string",
                e.message()
            )
        }
        Err(_) => Ok(toml::Value::String(v.to_string())),
    }
}

/// Appends "did you mean `x`?" to serde's "unknown field/variant `y`, expected one of …".
pub fn suggest(msg: &str) -> String {
    let Some(i) = msg
        .find("unknown field `")
        .or_else(|| msg.find("unknown variant `"))
    else {
        return msg.to_string();
    };
    let rest = &msg[i..];
    let start = rest.find('`').unwrap() + 1;
    let Some(len) = rest[start..].find('`') else {
        return msg.to_string();
    };
    let got = &rest[start..start + len];
    // The candidates follow the name on its line (the name itself may hold a newline).
    let after = start + len + 1;
    let line_end = rest[after..].find('\n').map_or(rest.len(), |e| after + e);
    let candidates: Vec<&str> = rest[after..line_end]
        .split('`')
        .skip(1)
        .step_by(2)
        .collect();
    match candidates
        .iter()
        .min_by_key(|c| edit_distance(got, c))
        .filter(|c| edit_distance(got, c) <= got.len().max(c.len()) / 2 + 1)
    {
        Some(best) => format!("{}\ndid you mean `{best}`?", msg.trim_end()),
        None => msg.to_string(),
    }
}

/// Levenshtein distance.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}
