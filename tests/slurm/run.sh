#!/usr/bin/env bash
# A real one-node Slurm (Debian's packages) and a campaign whose jobs are all
# done by pilots that `avmfss slurm submit` launched. Run by .ci/run after
# the release build; needs root. If Slurm cannot start, it says exactly why
# and fails. The configuration follows shared/docs/slurm-single-node.md.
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

"$bin" slurm submit --server "$url" --workers 2 --time 00:05:00 --cpus-per-task 1 --workdir "$work/pilots" \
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
echo "slurm test: 1 passed, 0 failed"
