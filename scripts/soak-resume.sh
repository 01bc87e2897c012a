#!/usr/bin/env bash
# Soak test of interrupted runs (outside CI: minutes): until CYCLES runs have been killed, start
# or `--resume` a built-in run and kill it with SIGKILL (one that finishes first is not counted
# as a cycle). Each time a run finishes, its files must equal those of the uninterrupted run bit
# for bit and no temporary file may be left in its directory; then a fresh interrupted run
# begins. Prints the counts at the end.
#
#   cargo build --release --bin ipl && scripts/soak-resume.sh [--online] [CYCLES] [WORK_DIR]
#
# Offline (default): IPL-IQL on the built-in task, a checkpoint every 50 updates.
# --online: the online loop (`[data] source = "online"`), alternating IPL-SAC and PEBBLE (whose
#   checkpoints hold the replay buffer, the labelled queries and, for PEBBLE, the reward
#   ensemble); the labelled-query set of the finished run (feedback.json) is compared too.
#
# Half of the kills come at a random moment; the other half with strace (Debian package
# `strace`) at the N-th `write`, `fsync` or `rename` system call, N drawn from the counts the
# uninterrupted run makes, so they land inside checkpoint and log writes, which are too short
# to be hit by chance. Without strace every kill is a timed one.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
online=0
if [[ "${1:-}" == --online ]]; then online=1; shift; fi
cycles="${1:-200}"
work="${2:-$(mktemp -d)}"
mkdir -p "$work"
ipl="${IPL_BIN:-$repo/target/release/ipl}"
[[ -x "$ipl" ]] || { echo "build it first: cargo build --release --bin ipl" >&2; exit 1; }
have_strace=0
command -v strace >/dev/null && have_strace=1

compared=(config.toml metrics.csv eval.csv last.safetensors best.safetensors)
if ((online)); then
    compared+=(feedback.json)
    # A short schedule: 4 feedback rounds, an evaluation (and so a checkpoint at the next
    # episode end) every 400 steps.
    common=(--quiet --seed 3 --set train.steps=2400 --set train.eval_every=400
            --set train.eval_episodes=2 --set train.log_every=100
            --set data.online.random_steps=400 --set data.online.feedback_every=400
            --set data.online.queries_per_round=40 --set data.online.max_feedback=160)
    presets=(ipl_sac pebble)
    args_of() { echo "train $repo/configs/builtin/online/$1.toml"; }
else
    # A short run with a checkpoint every 50 updates, so kills land before, between and after.
    common=(--quiet --seed 3 --set train.steps=600 --set train.eval_every=50
            --set train.eval_episodes=2 --set train.log_every=25)
    presets=(ipl_iql)
    args_of() { echo "train $repo/configs/builtin/$1.toml"; }
fi

# Per preset: the uninterrupted run, its duration, and its system-call counts.
declare -A ref_secs calls
for p in "${presets[@]}"; do
    read -ra a <<<"$(args_of "$p")"
    "$ipl" "${a[@]}" "${common[@]}" --out "$work/reference-$p" >/dev/null
    ref_secs[$p]="$( { /usr/bin/time -f %e "$ipl" "${a[@]}" "${common[@]}" --out "$work/timing" >/dev/null; } 2>&1 | tail -1)"
    rm -rf "$work/timing"
    if ((have_strace)); then
        strace -f -c -o "$work/counts" -e trace=write,fsync,rename \
            "$ipl" "${a[@]}" "${common[@]}" --out "$work/timing" >/dev/null
        rm -rf "$work/timing"
        for sc in write fsync rename; do
            calls[$p.$sc]="$(awk -v s="$sc" '$NF == s { print $4 }' "$work/counts")"
        done
    fi
done

RANDOM=12345
runs=0 kills=0 injected=0 finished_early=0 resumes=0 attempts=0
run_index=0
preset_of() { echo "${presets[$((run_index % ${#presets[@]}))]}"; }
run="$work/run$run_index"
check_finished() {  # $1: the run directory, $2: its preset, $3: where (for messages)
    for f in "${compared[@]}"; do
        cmp -s "$work/reference-$2/$f" "$1/$f" ||
            { echo "$3: $1/$f differs from the uninterrupted run" >&2; exit 1; }
    done
    local left; left="$(find "$1" -name '*tmp*')"
    [[ -z "$left" ]] || { echo "$3: temporary files left: $left" >&2; exit 1; }
}
for ((c = 1; kills < cycles; c++)); do
    attempts=$c
    p="$(preset_of)"
    read -ra a <<<"$(args_of "$p")"
    flag=()
    [[ -e "$run/config.toml" ]] && { flag=(--resume); resumes=$((resumes + 1)); }
    cmd=("$ipl" "${a[@]}" "${common[@]}" --out "$run" "${flag[@]}")
    if ((have_strace && c % 2 == 0)); then
        # SIGKILL at the N-th call of one kind, inside a write in progress
        kinds=(write fsync rename)
        sc="${kinds[$((RANDOM % 3))]}"
        total="${calls[$p.$sc]:-1}"
        n=$((RANDOM % total + 1))
        strace -qq -f -o /dev/null -e trace="$sc" -e inject="$sc":signal=KILL:when="$n" \
            "${cmd[@]}" >/dev/null 2>"$work/stderr" &
        rc=0
        wait $! 2>/dev/null || rc=$?
        [[ "$rc" == 137 ]] && injected=$((injected + 1))
    else
        "${cmd[@]}" >/dev/null 2>"$work/stderr" &
        pid=$!
        # A random moment within the first 60% of the uninterrupted run's duration (a resumed
        # run has less left to do; later moments would mostly find it finished).
        sleep "$(awk -v r="$RANDOM" -v t="${ref_secs[$p]}" 'BEGIN { printf "%.3f", r / 32767 * t * 0.6 }')"
        kill -9 "$pid" 2>/dev/null || true
        rc=0
        wait "$pid" 2>/dev/null || rc=$?
    fi
    case "$rc" in
        0) finished_early=$((finished_early + 1)) ;;
        137) kills=$((kills + 1)) ;;
        *) echo "cycle $c: ipl exited with $rc:" >&2; cat "$work/stderr" >&2; exit 1 ;;
    esac
    if [[ -e "$run/done.json" ]]; then
        check_finished "$run" "$p" "cycle $c"
        runs=$((runs + 1))
        rm -rf "$run"
        run_index=$((run_index + 1))
        run="$work/run$run_index"
    fi
done
# Finish the last interrupted run and check it too.
if [[ -e "$run/config.toml" ]]; then
    p="$(preset_of)"
    read -ra a <<<"$(args_of "$p")"
    "$ipl" "${a[@]}" "${common[@]}" --out "$run" --resume >/dev/null
    check_finished "$run" "$p" "final"
    runs=$((runs + 1))
fi
echo "soak ($( ((online)) && echo "online: ${presets[*]}" || echo offline)):" \
     "$kills runs killed with SIGKILL in $attempts starts ($injected of them inside a" \
     "write/fsync/rename system call, $finished_early finished before the kill, $resumes" \
     "with --resume); $runs runs completed, each byte-identical to the uninterrupted one," \
     "no temporary file left"
