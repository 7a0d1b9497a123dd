#!/usr/bin/env bash
# A study on a real Slurm cluster: starts a single-node cluster on this
# machine (munged, slurmctld, slurmd, each on private sockets, ports and
# state), runs a 100 000-case study as `backlash slurm --shards 4 --submit`,
# waits (bounded) for the merge job, checks the merged tables are the ones a
# single-machine run writes, and stops every daemon it started by its PID,
# on failure too (printing their logs).
#
#   bash tests/slurm/run.sh            # after `cargo build --release`
#
# Needs root (it installs Debian's munge and slurm packages if missing, and
# starts munged as the munge user). Prints its wall time.
set -euo pipefail

repo=$(cd "$(dirname "$0")/../.." && pwd)
target=${CARGO_TARGET_DIR:-$repo/target}
bin=$target/release/backlash
start_time=$(date +%s.%N)

log() { echo "slurm-test: $*"; }

if [ ! -x "$bin" ]; then
    log "building $bin"
    (cd "$repo" && cargo build --release --quiet)
fi

packages="munge slurmctld slurmd slurm-client"
if ! command -v munged >/dev/null || ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null; then
    log "installing $packages"
    export DEBIAN_FRONTEND=noninteractive
    if ! timeout 300 apt-get install -y -q $packages >/tmp/backlash-slurm-apt.log 2>&1; then
        timeout 300 apt-get update -q >>/tmp/backlash-slurm-apt.log 2>&1 || true
        timeout 300 apt-get install -y -q $packages >>/tmp/backlash-slurm-apt.log 2>&1 || {
            tail -20 /tmp/backlash-slurm-apt.log
            exit 1
        }
    fi
fi

work=$(mktemp -d /tmp/backlash-slurm.XXXXXX)
chmod 755 "$work"
# The results go under a folder whose name has a space and a percent sign,
# which the #SBATCH --output line must quote and escape.
out="$work/out dir 5%"
mkdir -p "$work/munge" "$work/slurm/state" "$work/slurm/spool" "$out"
pids=()
status_ok=0

stop_daemons() {
    local p
    for p in "${pids[@]}"; do
        kill -TERM "$p" 2>/dev/null || true
    done
    for p in "${pids[@]}"; do
        # Bounded wait, then the hard way.
        for _ in $(seq 1 50); do
            kill -0 "$p" 2>/dev/null || break
            sleep 0.1
        done
        kill -KILL "$p" 2>/dev/null || true
        wait "$p" 2>/dev/null || true
    done
    pids=()
}

cleanup() {
    local rc=$?
    stop_daemons
    if [ "$status_ok" != 1 ]; then
        for f in "$work"/munge/munged.log "$work"/munge/munged.console "$work"/slurm/*.log "$work"/slurm/*.console "$out"/*/slurm/*.out; do
            [ -f "$f" ] || continue
            echo "----- $f (last 40 lines)"
            tail -40 "$f"
        done
        log "FAILED (exit $rc); the work folder $work is kept"
    else
        rm -rf "$work"
    fi
    exit "$rc"
}
trap cleanup EXIT

# munge: a private key, socket and pid file, so a munged the machine runs is untouched.
chown munge:munge "$work/munge"
dd if=/dev/urandom of="$work/munge/munge.key" bs=1024 count=1 status=none
chown munge:munge "$work/munge/munge.key"
chmod 400 "$work/munge/munge.key"
socket=$work/munge/munge.socket

start_munged() {
    setpriv --reuid=munge --regid=munge --init-groups \
        munged --foreground --force --socket="$socket" --key-file="$work/munge/munge.key" \
        --pid-file="$work/munge/munged.pid" --log-file="$work/munge/munged.log" --seed-file="$work/munge/munge.seed" \
        >>"$work/munge/munged.console" 2>&1 &
    pids+=($!)
    for _ in $(seq 1 50); do
        [ -S "$socket" ] && return 0
        sleep 0.1
    done
    return 1
}

host=$(hostname -s)
node=$(slurmd -C | head -1)
export SLURM_CONF=$work/slurm/slurm.conf
cat >"$SLURM_CONF" <<CONF
ClusterName=backlash-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
AuthInfo=socket=$socket
StateSaveLocation=$work/slurm/state
SlurmdSpoolDir=$work/slurm/spool
SlurmctldPidFile=$work/slurm/slurmctld.pid
SlurmdPidFile=$work/slurm/slurmd.pid
SlurmctldLogFile=$work/slurm/slurmctld.log
SlurmdLogFile=$work/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
SchedulerParameters=batch_sched_delay=0
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MinJobAge=600
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF

start_slurm() {
    slurmctld -D -c -f "$SLURM_CONF" >>"$work/slurm/slurmctld.console" 2>&1 &
    pids+=($!)
    slurmd -D -f "$SLURM_CONF" >>"$work/slurm/slurmd.console" 2>&1 &
    pids+=($!)
    for _ in $(seq 1 150); do
        if sinfo -h -N -o '%T' 2>/dev/null | grep -qx idle; then
            return 0
        fi
        sleep 0.2
    done
    return 1
}

started=0
for attempt in 1 2; do
    if start_munged && start_slurm; then
        started=1
        break
    fi
    log "start-up attempt $attempt failed; retrying"
    stop_daemons
    sleep 1
done
[ "$started" = 1 ] || { log "the cluster did not come up"; exit 1; }
log "cluster up: $(sinfo -h -o '%P %D %T %c CPUs')"

study=$work/study.json
cat >"$study" <<'JSON'
{
  "name": "slurm_100k",
  "title": "100 000 cases as a Slurm job array",
  "grid": {
    "bore_moment": ["paper", "gas_momentum"],
    "k": { "linspace": [1.6e7, 2.0e7, 5] },
    "zeta": { "linspace": [0.05, 0.2, 5] },
    "e": { "linspace": [-0.1, 0.1, 20] },
    "d": { "linspace": [-0.6, 0.6, 100] }
  },
  "expect": [
    { "id": "dir", "claim": "the initial direction follows the sign of e",
      "check": { "relation": "sign_equals", "metric": "initial_direction", "axis": "e" } }
  ]
}
JSON

cluster_start=$(date +%s.%N)
submitted=$("$bin" slurm "$study" --shards 4 --cpus-per-task 1 -o "$out" --submit)
echo "$submitted"
array=$(echo "$submitted" | awk '$1 == "array" {print $2}')
merge=$(echo "$submitted" | awk '$1 == "merge" {print $2}')
[ -n "$array" ] && [ -n "$merge" ] || { log "no job ids from backlash slurm"; exit 1; }

# squeue polling (bounded): the array and the merge leave the queue when done.
deadline=$(( $(date +%s) + 300 ))
while [ -n "$(squeue -h -j "$array,$merge" -o '%i' 2>/dev/null)" ]; do
    if [ "$(date +%s)" -ge "$deadline" ]; then
        squeue
        log "jobs still queued after 300 s"
        exit 1
    fi
    sleep 0.2
done
cluster_end=$(date +%s.%N)
state=$(scontrol show job "$merge" | tr ' ' '\n' | awk -F= '$1 == "JobState" {print $2}')
[ "$state" = COMPLETED ] || { scontrol show job "$merge"; log "merge job $merge ended $state"; exit 1; }

"$bin" run "$study" -o "$work/single" --quiet >/dev/null
for t in cases.parquet expectations.parquet study.json; do
    cmp "$work/single/slurm_100k/$t" "$out/slurm_100k/$t" || { log "$t differs from the single-machine run"; exit 1; }
done
[ ! -e "$out/slurm_100k/series.parquet" ]
# Each array task's log is where the quoted #SBATCH --output line put it.
logs=$(find "$out/slurm_100k/slurm" -name 'backlash-slurm_100k-shards-*.out' | wc -l)
[ "$logs" = 4 ] || { ls -la "$out/slurm_100k/slurm"; log "$logs task logs under the output folder, not 4"; exit 1; }

end_time=$(date +%s.%N)
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", b - a }'; }
log "PASSED: 100000 cases as 4 array tasks + merge in $(elapsed "$cluster_start" "$cluster_end") s on the cluster; whole script $(elapsed "$start_time" "$end_time") s"
status_ok=1
echo "slurm: 1 passed, 0 failed"
