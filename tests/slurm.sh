#!/usr/bin/env bash
# tests/slurm.sh [BIN]: `twin sweep` on a real Slurm (issue 15).
#
# Installs Debian's slurm-wlm and munge when missing (root), starts a private
# munged, slurmctld and slurmd on localhost (2 CPUs; state, sockets and logs
# in a temporary folder, ports 16817/16818), then:
#  1. `twin sweep --slurm --submit --shards 4`: the array and its merge job
#     (afterany); the merged files equal the unsharded run's (cmp);
#  2. the same array submitted held, shard 2 cancelled with scancel, released:
#     the merge job fails and names shard 2; `sbatch --array=2` reruns it and
#     the merge then completes and equals the unsharded run.
# Stops the daemons it started (by their pid files) on exit.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=$(realpath "${1:-$ROOT/target/release/twin}")
SPEC=$ROOT/tests/sweep/small.toml
W=$(mktemp -d /tmp/twin-slurm.XXXXXX)
chmod 755 "$W"
log() { echo "slurm.sh: $*"; }
fail() { echo "slurm.sh: FAIL: $*" >&2; for f in "$W"/log/*.log; do echo "== $f"; tail -20 "$f"; done >&2; exit 1; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    log "installing slurm-wlm and munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >"$W/apt.log" 2>&1 \
        || { tail -20 "$W/apt.log"; exit 1; }
fi

stop() {
    local pids=""
    for p in slurmd slurmctld munged; do
        if [ -s "$W/$p.pid" ]; then pids="$pids $(cat "$W/$p.pid")"; fi
    done
    for pid in $pids; do kill "$pid" 2>/dev/null || true; done
    # Wait (at most 10 s) until they have exited.
    for _ in $(seq 20); do
        alive=""
        for pid in $pids; do kill -0 "$pid" 2>/dev/null && alive=1; done
        [ -z "$alive" ] && break
        sleep 0.5
    done
    [ -n "${KEEP:-}" ] || rm -rf "$W"
}
trap stop EXIT

mkdir -p "$W/munge" "$W/spool/ctld" "$W/spool/d" "$W/log"
chmod 700 "$W/munge"
head -c 1024 /dev/urandom >"$W/munge/munge.key"
chmod 400 "$W/munge/munge.key"
munged --force --key-file="$W/munge/munge.key" --socket="$W/munge/munge.sock" \
    --pid-file="$W/munged.pid" --log-file="$W/log/munged.log" --seed-file="$W/munge/seed" \
    || fail "munged did not start"

HOST=$(hostname -s)
export SLURM_CONF=$W/slurm.conf
cat >"$SLURM_CONF" <<CONF
ClusterName=twintest
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
AuthInfo=socket=$W/munge/munge.sock
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MinJobAge=600
StateSaveLocation=$W/spool/ctld
SlurmdSpoolDir=$W/spool/d
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/log/slurmctld.log
SlurmdLogFile=$W/log/slurmd.log
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -c || fail "slurmctld did not start"
slurmd -N localhost || fail "slurmd did not start"
for _ in $(seq 60); do
    state=$(sinfo -h -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 1
done
[ "$state" = idle ] || fail "the node is '$state', not idle"
log "slurm up ($(sinfo -h -o '%P %D %c %t'))"

# Wait until none of the jobs $* is pending or running (at most 3 minutes).
wait_jobs() {
    for _ in $(seq 180); do
        [ -z "$(squeue -h -j "$1" -o %i 2>/dev/null)" ] && return 0
        sleep 1
    done
    fail "jobs $1 still queued after 3 minutes: $(squeue -j "$1")"
}
job_state() { scontrol show job "$1" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -1; }
same_as_ref() {
    for f in "$W"/ref/*; do
        cmp "$f" "$1/$(basename "$f")" || fail "$1/$(basename "$f") differs from the unsharded run"
    done
}

"$BIN" sweep "$SPEC" --out "$W/ref" --threads 2 >/dev/null
log "unsharded run: $(ls "$W/ref" | wc -l) files"

# 1. Submitted by twin itself.
out=$("$BIN" sweep "$SPEC" --slurm --submit --shards 4 --threads 1 --out "$W/run")
ids=$(echo "$out" | sed -n 's/^submitted array job \([0-9]*\) and merge job \([0-9]*\)$/\1 \2/p')
[ -n "$ids" ] || fail "no job ids in: $out"
set -- $ids
log "array $1, merge $2"
wait_jobs "$1,$2"
[ "$(job_state "$2")" = COMPLETED ] || fail "merge job $2 is $(job_state "$2"): $(cat "$W/run/slurm/merge-$2.log")"
same_as_ref "$W/run"
log "merged result of 4 Slurm shards equals the unsharded run"

# 2. A lost shard: held, shard 2 cancelled, released.
"$BIN" sweep "$SPEC" --slurm --shards 4 --threads 1 --out "$W/lost" >/dev/null
arr=$(sbatch --parsable --hold "$W/lost/slurm/sweep.sbatch" | cut -d';' -f1)
scancel "${arr}_2"
scontrol release "$arr"
mrg=$(sbatch --parsable --dependency=afterany:"$arr" "$W/lost/slurm/merge.sbatch" | cut -d';' -f1)
wait_jobs "$arr,$mrg"
[ "$(job_state "$mrg")" = FAILED ] || fail "merge job $mrg is $(job_state "$mrg"), not FAILED"
mlog=$W/lost/slurm/merge-$mrg.log
grep -q "shard 2/4: missing" "$mlog" || fail "$mlog does not name shard 2: $(cat "$mlog")"
if grep -q "shard [013]/4: missing" "$mlog"; then fail "$mlog names a shard that ran"; fi
[ ! -e "$W/lost/table.csv" ] || fail "a failed merge wrote table.csv"
log "cancelled shard 2: the merge failed and named it: $(grep missing "$mlog")"
again=$(sbatch --parsable --array=2 "$W/lost/slurm/sweep.sbatch" | cut -d';' -f1)
mrg2=$(sbatch --parsable --dependency=afterany:"$again" "$W/lost/slurm/merge.sbatch" | cut -d';' -f1)
wait_jobs "$again,$mrg2"
[ "$(job_state "$mrg2")" = COMPLETED ] || fail "merge job $mrg2 is $(job_state "$mrg2"): $(cat "$W/lost/slurm/merge-$mrg2.log")"
same_as_ref "$W/lost"
log "resubmitted shard 2: the merge completed and equals the unsharded run"
log "ok"
