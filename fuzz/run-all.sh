#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600) one after another, then merges into
# corpus/<target>/ only the new inputs that add coverage. Prints a table of executions and
# findings (crash, timeout and out-of-memory inputs land in artifacts/<target>/).
#
#   fuzz/run-all.sh [SECONDS] [TARGET ...]      (from anywhere; see fuzz/README.md)
set -uo pipefail
cd "$(dirname "$0")"
secs="${1:-600}"
shift || true
targets=("$@")
((${#targets[@]})) || targets=(npz pickle run_config d4rl robomimic minari checkpoint)
work="$(mktemp -d)"
cargo fuzz build --sanitizer none >/dev/null 2>&1 || { echo "cargo fuzz build failed" >&2; exit 1; }
printf '%-11s %10s %8s %8s %9s\n' target executions exec/s findings corpus
for t in "${targets[@]}"; do
    mkdir -p "$work/$t" "artifacts/$t"
    before="$(ls "artifacts/$t" | wc -l)"
    # Fork mode: a finding is written to artifacts/ and the run goes on for its whole time.
    cargo fuzz run --sanitizer none "$t" "$work/$t" "corpus/$t" -- \
        -max_total_time="$secs" -rss_limit_mb=4096 -malloc_limit_mb=4096 -timeout=30 \
        -fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 >"$work/$t.log" 2>&1
    # The last progress line of the fork-mode parent: "#<executions>: cov: … time: <s>s …".
    # Its own exec/s is the last job's rate, so the rate is executions over seconds.
    last="$(grep -E '^#[0-9]+: .*time: [0-9]+s' "$work/$t.log" | tail -1)"
    runs="$(sed -E 's/^#([0-9]+):.*/\1/' <<<"$last")"
    took="$(sed -E 's/.* time: ([0-9]+)s.*/\1/' <<<"$last")"
    rate=$(( ${runs:-0} / (${took:-0} > 0 ? ${took:-1} : 1) ))
    found=$(( $(ls "artifacts/$t" | wc -l) - before ))
    # A small set covering what seeds, kept entries and this run's inputs cover; the seeds and
    # the findings (found-*) stay under their names, the rest is replaced (entries are named by
    # their SHA-1).
    mkdir -p "$work/$t.min"
    cargo fuzz run --sanitizer none "$t" "$work/$t.min" "corpus/$t" "$work/$t" -- \
        -set_cover_merge=1 >"$work/$t.merge.log" 2>&1
    find "corpus/$t" -type f ! -name 'seed-*' ! -name 'found-*' -delete
    seeds="$(sha1sum corpus/"$t"/seed-* corpus/"$t"/found-* 2>/dev/null | cut -d' ' -f1)"
    for f in "$work/$t.min"/*; do
        grep -qx "$(basename "$f")" <<<"$seeds" && continue
        # tests/fuzz_corpus.rs replays the corpus in the test process, without the HDF5
        # targets' memory limit: an input that needs more than 256 MB (one on which HDF5
        # allocates without bound until the limit stops it) stays out.
        if cargo fuzz run --sanitizer none "$t" "$f" -- -rss_limit_mb=256 >/dev/null 2>&1; then
            cp "$f" "corpus/$t/"
        else
            echo "$t: left out of the corpus (over 256 MB or failing): $(basename "$f")" >&2
        fi
    done
    printf '%-11s %10s %8s %8s %9s\n' "$t" "${runs:-?}" "${rate:-?}" "$found" "$(ls "corpus/$t" | wc -l)"
done
echo "logs: $work"
