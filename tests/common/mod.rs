//! Shared by the integration tests.

use ipl::core::nn::CheckpointReader;
use ipl::core::OfflineRL;
use std::collections::BTreeMap;

/// Every tensor of `agent`'s checkpoint (networks, optimiser moments, counters) by name, saved to
/// `dir/name`: what "one update changes a parameter" and "two agents are identical" compare.
pub fn checkpoint_tensors(
    agent: &dyn OfflineRL,
    dir: &std::path::Path,
    name: &str,
) -> BTreeMap<String, Vec<f32>> {
    let path = dir.join(name);
    agent.save(&path).unwrap();
    let r = CheckpointReader::open(&path).unwrap();
    r.names()
        .into_iter()
        .map(|n| (n.to_string(), r.tensor_any(n).unwrap().1.to_vec()))
        .collect()
}
