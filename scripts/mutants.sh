#!/usr/bin/env bash
# Mutation testing of the numerical core with cargo-mutants (not part of .ci/run: each mutant
# rebuilds the crates above the mutated one, about 10 s to build and up to 30 s to test here,
# and the list holds about 1 000 mutants; run it file by file, across sessions if need be).
#
#   cargo install cargo-mutants --locked
#   scripts/mutants.sh                       # every listed file
#   scripts/mutants.sh ipl-core/src/losses.rs # some of them
#   scripts/mutants.sh --table               # the caught / missed / unviable table so far
#
# Each file is mutated with only the test targets that cover it (the scope table below), in
# place: the script edits the sources while it runs, so build nothing else in that checkout
# meanwhile, or run it in a checkout of its own with its own target directory (cargo names a
# workspace crate's artifacts by its path relative to the workspace, so two checkouts sharing
# one target directory overwrite each other's builds):
#   git worktree add ../ipl-mutants HEAD && cd ../ipl-mutants && scripts/mutants.sh
# Results go to mutants/<file>/mutants.out (caught.txt, missed.txt, unviable.txt, timeout.txt).
# Mutants that are equivalent to the original (no test can tell them apart) are excluded by
# the regexes in .cargo/mutants.toml, each with the reason next to it.
set -euo pipefail
cd "$(dirname "$0")/.."

# file → "packages whose tests run|the cargo test target selection"
declare -A scope=(
  [ipl-core/src/losses.rs]="ipl-core,ipl|--lib --test loss_fixtures --test golden_update --test ipl_learner"
  [ipl-core/src/preference.rs]="ipl-core,ipl|--lib --test loss_fixtures --test golden_update --test rankings --test dpo_special_case --test ipl_learner"
  [ipl-core/src/regularizer.rs]="ipl-core,ipl|--lib --test loss_fixtures --test golden_update"
  [ipl-core/src/ranking.rs]="ipl-core,ipl|--lib --test rankings"
  [ipl-core/src/layout.rs]="ipl-core,ipl|--lib --test loss_fixtures --test golden_update --test rankings --test ipl_learner"
  [ipl-core/src/nn/mlp.rs]="ipl-core,ipl|--lib --test golden_update --test ipl_learner"
  [ipl-core/src/nn/actor.rs]="ipl-core,ipl|--lib --test loss_fixtures --test golden_update --test ipl_learner"
  [ipl-core/src/nn/adam.rs]="ipl-core,ipl|--lib --test golden_update --test ipl_learner"
  [ipl-core/src/nn/squashed.rs]="ipl-core|--lib"
  # the `Nets` helpers that read `Actor::obs_dim` serve plugin backends: the plugin example tests them
  [ipl-core/src/nn/policy.rs]="ipl-core,ipl,ipl-plugin-example|--lib --test online_sac --test conformance --test golden_update --test ipl_learner --test loss_fixtures --test plugin"
  [ipl-algos/src/ipl.rs]="ipl-algos,ipl|--lib --test golden_update --test ipl_learner --test conformance --test rankings --test dpo_special_case"
  [ipl-algos/src/td.rs]="ipl-algos,ipl|--lib --test ipl_learner --test conformance --test online_sac"
  [ipl-algos/src/value_net.rs]="ipl-algos,ipl|--lib --test golden_update --test ipl_learner --test conformance"
  [ipl-algos/src/awac.rs]="ipl-algos,ipl|--lib --test conformance"
  [ipl-algos/src/sac.rs]="ipl-algos,ipl|--lib --test conformance --test online_sac"
  [ipl-algos/src/reward.rs]="ipl-algos,ipl|--lib --test ipl_learner --test conformance --test online_sac"
  # online_sac: the actor a backend's policy extraction needs is checked at construction (check_policy)
  [ipl-algos/src/actor_critic.rs]="ipl-algos,ipl|--lib --test golden_update --test ipl_learner --test conformance --test online_sac"
  # the reward models of issue 35: their own unit tests hold the numbers (central differences,
  # numpy fixtures, hand-worked likelihoods)
  [ipl-algos/src/reward/brex.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/sequence.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/sequence_model.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/nmr.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/nmr/net.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/pt.rs]="ipl-algos|--lib"
  [ipl-algos/src/reward/pt/net.rs]="ipl-algos|--lib"
)
files=(
  ipl-core/src/losses.rs ipl-core/src/preference.rs ipl-core/src/regularizer.rs
  ipl-core/src/ranking.rs ipl-core/src/layout.rs ipl-core/src/nn/mlp.rs ipl-core/src/nn/actor.rs
  ipl-core/src/nn/adam.rs ipl-core/src/nn/squashed.rs ipl-core/src/nn/policy.rs
  ipl-algos/src/ipl.rs ipl-algos/src/td.rs ipl-algos/src/value_net.rs
  ipl-algos/src/awac.rs ipl-algos/src/sac.rs ipl-algos/src/reward.rs ipl-algos/src/actor_critic.rs
  ipl-algos/src/reward/brex.rs ipl-algos/src/reward/sequence.rs ipl-algos/src/reward/nmr.rs
  ipl-algos/src/reward/sequence_model.rs ipl-algos/src/reward/nmr/net.rs ipl-algos/src/reward/pt.rs ipl-algos/src/reward/pt/net.rs
)

count() { if [[ -f $1 ]]; then grep -c . "$1" || true; else echo 0; fi; }

table() {
  echo "| file | caught | missed | unviable | timeout | caught share of viable |"
  echo "|---|---:|---:|---:|---:|---:|"
  for f in "${files[@]}"; do
    local out="mutants/$f/mutants.out"
    [[ -d $out ]] || continue
    local c m u t
    c=$(count "$out/caught.txt"); m=$(count "$out/missed.txt")
    u=$(count "$out/unviable.txt"); t=$(count "$out/timeout.txt")
    local viable=$((c + m + t))
    local share="–"
    ((viable > 0)) && share="$((100 * c / viable)) %"
    echo "| \`$f\` | $c | $m | $u | $t | $share |"
  done
}

if [[ ${1:-} == --table ]]; then
  table
  exit 0
fi
command -v cargo-mutants >/dev/null || {
  echo "cargo-mutants is not installed: cargo install cargo-mutants --locked" >&2
  exit 2
}
(($# > 0)) && files=("$@")
for f in "${files[@]}"; do
  [[ -n ${scope[$f]:-} ]] || { echo "$f: not in this script's scope table" >&2; exit 2; }
  IFS='|' read -r packages targets <<<"${scope[$f]}"
  mkdir -p "mutants/$f"
  echo "== $(date +%T) $f (tests: -p ${packages//,/ -p } $targets)"
  # The target selection goes to every cargo call, the build (`cargo test --no-run`) included:
  # given to the test call only, each mutant would build every test target of the packages.
  target_args=()
  for word in $targets; do target_args+=("--cargo-arg=$word"); done
  cargo mutants --workspace --in-place --baseline skip --timeout 300 --build-timeout 900 \
    --file "$f" --test-package "$packages" --output "mutants/$f" "${target_args[@]}" || true
done
table
