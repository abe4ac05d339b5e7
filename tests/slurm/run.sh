#!/usr/bin/env bash
# A real one-node Slurm (Debian's packages) and a campaign whose jobs are all
# done by pilots that `avmfss slurm submit` launched. Run by .ci/run after
# the release build; needs root. If Slurm cannot start, it says exactly why
# and fails. Slurm 22.05 from Debian, without systemd: munge, then slurmctld and
# slurmd as root, one node named localhost (its real host name as
# NodeHostname), no accounting (so job states come from squeue and scontrol).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin="$root/target/release/avmfss"
work=$(mktemp -d)
server_pid=""

cleanup() {
  scancel --name=avmfss-pilot >/dev/null 2>&1 || true
  [[ -n "$server_pid" ]] && kill "$server_pid" 2>/dev/null || true
  for d in slurmd slurmctld; do
    pid=$(pgrep -x "$d" || true)
    [[ -n "$pid" ]] && kill $pid 2>/dev/null || true
  done
}
trap cleanup EXIT

fail() {
  echo "slurm test FAILED: $*" >&2
  for f in /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log "$work/serve.log" "$work"/pilots/*.out; do
    [[ -f "$f" ]] && { echo "--- $f" >&2; tail -n 25 "$f" >&2; }
  done
  exit 1
}

[[ -x "$bin" ]] || fail "no $bin: run 'cargo build --release --locked' first"
[[ $(id -u) -eq 0 ]] || fail "this script starts slurmctld and slurmd as root"

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null || ! command -v curl >/dev/null; then
  apt-get update -qq || fail "apt-get update failed"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd munge slurm-client curl >/dev/null \
    || fail "could not install slurmctld, slurmd, munge and slurm-client from Debian's packages"
fi
mkdir -p /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge /etc/slurm

# munge first: Slurm authenticates with it.
if ! pgrep -x munged >/dev/null; then
  [[ -f /etc/munge/munge.key ]] || fail "no /etc/munge/munge.key (the munge package creates it)"
  munged --force 2>/dev/null || fail "munged did not start"
fi
munge -n | unmunge | grep -q "STATUS: *Success" || fail "munge -n | unmunge does not succeed"

# The node line from slurmd -C, renamed to localhost so SlurmctldHost resolves.
host=$(hostname)
node_line=$(slurmd -C | head -n 1 | sed "s/^NodeName=[^ ]*/NodeName=localhost NodeHostname=$host/")
[[ "$node_line" == NodeName=localhost* ]] || fail "slurmd -C printed no node line: $node_line"
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=local
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
ReturnToService=2
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
$node_line State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF

cleanup
sleep 1
slurmctld || fail "slurmctld did not start"
slurmd || fail "slurmd did not start"
for _ in $(seq 1 30); do
  sinfo -h -o "%T" 2>/dev/null | grep -q idle && break
  sleep 1
done
sinfo -h -o "%T" | grep -q idle || fail "the node is not idle after 30 s: $(sinfo 2>&1)"
timeout 30 srun -N1 hostname >/dev/null || fail "srun -N1 hostname did not run within 30 s"
echo "slurm: up ($(sinfo -h -o '%N %c CPUs %T'))"

# The service, with no local workers: only pilots can do the jobs.
"$bin" serve --db "$work/a.db" --addr 127.0.0.1:0 --workers 0 --lease-secs 20 2> "$work/serve.log" &
server_pid=$!
url=""
for _ in $(seq 1 50); do
  url=$(grep -o 'listening on http://[0-9.:]*' "$work/serve.log" | head -n 1 | sed 's/listening on //' || true)
  [[ -n "$url" ]] && break
  sleep 0.2
done
[[ -n "$url" ]] || fail "the server did not start"
curl -sf -X POST "$url/api/campaigns" -d '{
  "name": "slurm", "grid": {"p0": [3.85], "v0": [0.4, 0.6], "N": [36, 64], "seeds": 3},
  "run": {"t_equil": 2, "t_run": 40}, "observe": {"t_lag_max": 20, "origin_interval": 2}
}' >/dev/null || fail "could not submit the campaign"

"$bin" slurm submit --server "$url" --pilots 2 --time 00:05:00 --cpus-per-task 1 --workdir "$work/pilots" \
  || fail "avmfss slurm submit failed"

state=""
for i in $(seq 1 240); do
  state=$(curl -sf "$url/api/campaigns/1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["state"])')
  [[ "$state" == done ]] && break
  (( i % 20 == 0 )) && "$bin" slurm status --server "$url"
  sleep 1
done
[[ "$state" == done ]] || fail "the campaign is not done after 4 minutes (state: $state)"
"$bin" slurm status --server "$url"

curl -sf "$url/api/campaigns/1/jobs" | python3 -c '
import json, sys
jobs = json.load(sys.stdin)
assert len(jobs) == 12, f"{len(jobs)} jobs"
assert all(j["state"] == "done" for j in jobs), [j["state"] for j in jobs]
pilots = {j["done_by"] for j in jobs}
assert all(p and p.startswith("remote:") and "slurm" in p for p in pilots), pilots
print(f"slurm: 12 jobs done by {len(pilots)} pilot thread(s): {sorted(pilots)}")
' || fail "not every job was done by a Slurm pilot"

# A campaign that extends its runs: the first pilot runs the grid's two jobs
# and leaves; their kept checkpoints stay with the service, and a pilot of a
# later allocation continues the longer runs from them.
scancel --name=avmfss-pilot >/dev/null 2>&1 || true
wait_no_pilots() {
  for _ in $(seq 1 120); do
    [[ -z "$(squeue -h -n avmfss-pilot 2>/dev/null)" ]] && return 0
    sleep 1
  done
  fail "pilots still listed after 2 minutes: $(squeue -n avmfss-pilot 2>&1)"
}
wait_no_pilots
curl -sf -X POST "$url/api/campaigns" -d '{
  "name": "slurm-extend", "grid": {"p0": [3.8], "v0": [0.6], "N": [16], "seeds": 2},
  "run": {"t_equil": 2, "t_run": 3}, "observe": {"t_lag_max": 3, "origin_interval": 0.3},
  "target": {"auto_extend": true}
}' >/dev/null || fail "could not submit the extending campaign"
# `--workers`, the old name of `--pilots`, still works.
"$bin" slurm submit --server "$url" --workers 1 --max-leases 2 --time 00:05:00 --workdir "$work/pilots" \
  || fail "avmfss slurm submit (first allocation) failed"
wait_no_pilots
kept=$(ls "$work/a.db.checkpoints" | grep -c -- '-final.ckpt$' || true)
[[ "$kept" -eq 2 ]] || fail "the first pilot's 2 jobs left $kept final checkpoints: $(ls "$work/a.db.checkpoints")"
"$bin" slurm submit --server "$url" --pilots 1 --time 00:05:00 --workdir "$work/pilots" \
  || fail "avmfss slurm submit (second allocation) failed"
state=""
for _ in $(seq 1 180); do
  state=$(curl -sf "$url/api/campaigns/2" | python3 -c 'import json,sys; print(json.load(sys.stdin)["state"])')
  [[ "$state" == done ]] && break
  sleep 1
done
[[ "$state" == done ]] || fail "the extending campaign is not done after 3 minutes (state: $state)"
resumed=$(grep -c 'resumes=true' "$work/serve.log" || true)
curl -sf "$url/api/campaigns/2/jobs" | RESUMED="$resumed" python3 -c '
import json, os, sys
jobs = json.load(sys.stdin)
grid = [j for j in jobs if j["extends"] is None]
longer = [j for j in jobs if j["extends"] is not None]
assert len(grid) == 2 and longer, jobs
first = {j["done_by"] for j in grid}
later = {j["done_by"] for j in longer}
assert len(first) == 1 and not (first & later), (first, later)
resumed = int(os.environ["RESUMED"])
assert resumed >= len(longer), f"{resumed} leases resumed a checkpoint for {len(longer)} longer runs"
print(f"slurm: {len(longer)} longer runs continued by {sorted(later)} from the checkpoints {sorted(first)} left")
' || fail "the longer runs did not continue from the first pilot's checkpoints"
echo "slurm test: 2 passed, 0 failed"
