#!/usr/bin/env bash
# Soak test of interrupted runs (outside CI: minutes): until CYCLES runs have been killed, start
# or `--resume` a built-in run and kill it with SIGKILL at a random moment (one that finishes
# first is not counted as a cycle); each time a run finishes,
# its files must equal those of the uninterrupted run bit for bit and no temporary file may be
# left in its directory, and a fresh interrupted run begins. Prints the counts at the end.
#
#   cargo build --release --bin ipl && scripts/soak-resume.sh [CYCLES] [WORK_DIR]
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cycles="${1:-200}"
work="${2:-$(mktemp -d)}"
ipl="${IPL_BIN:-$repo/target/release/ipl}"
[[ -x "$ipl" ]] || { echo "build it first: cargo build --release --bin ipl" >&2; exit 1; }
# A short run with a checkpoint every 50 updates, so kills land before, between and after them.
args=(train "$repo/configs/builtin/ipl_iql.toml" --quiet --seed 3
      --set train.steps=600 --set train.eval_every=50 --set train.eval_episodes=2
      --set train.log_every=25)
compared=(config.toml metrics.csv eval.csv last.safetensors best.safetensors)

"$ipl" "${args[@]}" --out "$work/reference" >/dev/null
ref_secs="$( { /usr/bin/time -f %e "$ipl" "${args[@]}" --out "$work/timing" >/dev/null; } 2>&1 | tail -1)"
rm -rf "$work/timing"

RANDOM=12345
runs=0 kills=0 finished_early=0 resumes=0
run="$work/run$runs"
attempts=0
for ((c = 1; kills < cycles; c++)); do
    attempts=$c
    flag=()
    [[ -e "$run/config.toml" ]] && { flag=(--resume); resumes=$((resumes + 1)); }
    "$ipl" "${args[@]}" --out "$run" "${flag[@]}" >/dev/null 2>"$work/stderr" &
    pid=$!
    # A random moment within the first 60% of the uninterrupted run's duration (a resumed run
    # has less left to do; later moments would mostly find it finished).
    sleep "$(awk -v r="$RANDOM" -v t="$ref_secs" 'BEGIN { printf "%.3f", r / 32767 * t * 0.6 }')"
    kill -9 "$pid" 2>/dev/null || true
    rc=0
    wait "$pid" 2>/dev/null || rc=$?
    case "$rc" in
        0) finished_early=$((finished_early + 1)) ;;
        137) kills=$((kills + 1)) ;;
        *) echo "cycle $c: ipl exited with $rc:" >&2; cat "$work/stderr" >&2; exit 1 ;;
    esac
    if [[ -e "$run/done.json" ]]; then
        for f in "${compared[@]}"; do
            cmp -s "$work/reference/$f" "$run/$f" || { echo "cycle $c: $run/$f differs from the uninterrupted run" >&2; exit 1; }
        done
        leftovers="$(find "$run" -name '*tmp*')"
        [[ -z "$leftovers" ]] || { echo "cycle $c: temporary files left: $leftovers" >&2; exit 1; }
        runs=$((runs + 1))
        rm -rf "$run"
        run="$work/run$runs"
    fi
done
# Finish the last interrupted run and check it too.
if [[ -e "$run/config.toml" ]]; then
    "$ipl" "${args[@]}" --out "$run" --resume >/dev/null
    for f in "${compared[@]}"; do
        cmp -s "$work/reference/$f" "$run/$f" || { echo "final: $run/$f differs" >&2; exit 1; }
    done
    [[ -z "$(find "$run" -name '*tmp*')" ]] || { echo "final: temporary files left" >&2; exit 1; }
    runs=$((runs + 1))
fi
echo "soak: $kills runs killed with SIGKILL at random moments in $attempts starts" \
     "($finished_early finished before the kill, $resumes with --resume); $runs runs completed," \
     "each byte-identical to the uninterrupted one, no temporary file left"
