#!/usr/bin/env bash
# A sweep under a real SLURM (outside .ci/run: it installs and starts daemons, as root):
#
#   cargo build --release --bin ipl && sudo scripts/slurm-test.sh
#
# Installs Debian's slurm-wlm and munge, starts a single-node cluster on this machine
# (munged, slurmctld and slurmd on localhost, no cgroups), writes the built-in sweep's job
# array with `ipl sweep --slurm`, submits it with `sbatch`, requeues one task mid-run with
# `scontrol requeue` once it has written a checkpoint, waits for the array, and checks that
# every run's logs (eval.csv, metrics.csv) and done.json equal those of the same sweep run
# locally (`ipl sweep --local`), byte for byte. Everything lives under $IPL_SLURM_DIR (default
# /tmp/ipl-slurm); the daemons are stopped on exit.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ipl="$(realpath "${IPL:-$repo/target/release/ipl}")"
work="${IPL_SLURM_DIR:-/tmp/ipl-slurm}"
[[ -x "$ipl" ]] || { echo "no ipl binary at $ipl (cargo build --release --bin ipl)" >&2; exit 2; }
[[ "$(id -u)" == 0 ]] || { echo "run as root: it installs packages and starts daemons" >&2; exit 2; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    echo "== apt-get install slurm-wlm munge"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi

rm -rf "$work"
mkdir -p "$work"/{state,spool,log}
host="$(hostname -s)"

echo "== munge"
mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
[[ -s /etc/munge/munge.key ]] || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null
chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge
chmod 0400 /etc/munge/munge.key
started_munge=""
if ! pgrep -x munged >/dev/null; then
    runuser -u munge -- munged
    started_munge=1
fi

echo "== slurm.conf for node $host"
conf_dir=/etc/slurm
mkdir -p "$conf_dir"
cat >"$conf_dir/slurm.conf" <<EOF
ClusterName=ipl
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
ReturnToService=2
JobRequeue=1
MpiDefault=none
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF

stop() {
    scancel --user root >/dev/null 2>&1 || true
    [[ -f "$work/slurmd.pid" ]] && kill "$(cat "$work/slurmd.pid")" 2>/dev/null || true
    [[ -f "$work/slurmctld.pid" ]] && kill "$(cat "$work/slurmctld.pid")" 2>/dev/null || true
    [[ -n "$started_munge" ]] && pkill -x munged 2>/dev/null || true
}
trap stop EXIT
echo "== slurmctld, slurmd"
slurmctld
slurmd
for _ in $(seq 50); do
    sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)' && break
    sleep 0.2
done
sinfo

# The built-in sweep (IPL, MR, oracle IQL × seeds 1-3), long enough to be requeued mid-run.
sweep="$repo/configs/sweeps/builtin.toml"
set_args=(--out "$work/slurm-runs")
echo "== ipl sweep --slurm"
cd "$work"
"$ipl" sweep "$sweep" "${set_args[@]}" --slurm --max-parallel "$(nproc)"
job=$(sbatch --parsable "$work/slurm-runs/sweep.sbatch")
echo "submitted job array $job"

# Requeue the first task that has a checkpoint but has not finished.
requeued=""
while [[ -z "$requeued" ]]; do
    for i in $(seq 0 8); do
        dir=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['runs'][int(sys.argv[2])]['out'])" \
            "$work/slurm-runs/manifest.json" "$i" 2>/dev/null) || continue
        [[ "$dir" = /* ]] || dir="$work/$dir"
        if [[ -f "$dir/last.safetensors" && ! -f "$dir/done.json" ]] \
            && squeue -h -j "${job}_$i" -t RUNNING | grep -q .; then
            scontrol requeue "${job}_$i"
            requeued="$i ($dir)"
            requeued_dir="$dir"
            break
        fi
    done
    if ! squeue -h -j "$job" | grep -q .; then
        echo "the array finished before a task could be requeued: lengthen the runs" >&2
        exit 1
    fi
    sleep 0.1
done
echo "requeued task $requeued"
while squeue -h -j "$job" | grep -q .; do sleep 1; done
sacct -j "$job" 2>/dev/null || true
grep -l "Requeue\|requeue" slurm-*.out 2>/dev/null || true

echo "== the same sweep, locally"
"$ipl" sweep "$sweep" --out "$work/local-runs" --local -j "$(nproc)"

echo "== compare"
status=0
runs=0
while IFS= read -r done_file; do
    rel="${done_file#"$work/slurm-runs/"}"
    run_dir="$(dirname "$rel")"
    for f in eval.csv metrics.csv done.json; do
        if ! cmp -s "$work/slurm-runs/$run_dir/$f" "$work/local-runs/$run_dir/$f"; then
            echo "DIFFERENT: $run_dir/$f" >&2
            status=1
        fi
    done
    runs=$((runs + 1))
done < <(find "$work/slurm-runs" -name done.json | sort)
echo "$runs runs compared; requeued: $requeued"
[[ "$runs" -gt 0 ]] || status=1
# the requeued run started twice (one TensorBoard file per start) and resumed the second time
starts=$(find "$requeued_dir/tb" -name 'events.out.tfevents.*' | wc -l)
echo "the requeued run started $starts times"
[[ "$starts" -ge 2 ]] || { echo "the requeued run did not start again" >&2; status=1; }
[[ "$status" == 0 ]] && echo "OK: every run under SLURM (one requeued mid-run) equals its local run"
exit "$status"
