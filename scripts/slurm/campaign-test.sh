#!/usr/bin/env bash
# The Slurm path tested for real (scripts/test.sh runs it): a single-node Slurm cluster on
# this machine (scripts/slurm/cluster.sh: Debian's slurmctld + slurmd + munge, on
# 127.0.0.1, started and stopped here), a campaign submitted as an array job of TASKS shards
# with scripts/slurm/campaign.sbatch, merged by a job that depends on it, and compared with
# the same campaign flown in one process: every statistic must be identical.
# Usage: scripts/slurm/campaign-test.sh [TASKS] [ENCOUNTERS]   (default 8, 200000)
# Prints one JSON line: tasks, wall time of the array job and of the whole test, the result.
set -euo pipefail
cd "$(dirname "$0")/../.."
tasks=${1:-8}
encounters=${2:-200000}
started=$(date +%s.%N)
scripts/slurm/cluster.sh install
cargo build --release --locked --quiet
bin=$PWD/target/release/px4-cas
tmp=$(mktemp -d)
state=$tmp/slurm
trap 'scripts/slurm/cluster.sh stop "$state" >/dev/null 2>&1 || true; rm -rf "$tmp"' EXIT
eval "$(scripts/slurm/cluster.sh start "$state")"
export SLURM_CONF

campaign="--scenario crossing --controller mcvi --encounters $encounters --seed 31"
# shellcheck disable=SC2086
"$bin" sim campaign $campaign --json > "$tmp/single.json" 2>/dev/null

mkdir -p "$tmp/parts" "$tmp/logs"
submitted=$(date +%s.%N)
job=$(OUT=$tmp/parts CAMPAIGN=$campaign PX4_CAS=$bin \
  sbatch --parsable --array=0-$((tasks - 1)) --chdir "$tmp/logs" scripts/slurm/campaign.sbatch)
merge=$(sbatch --parsable --dependency=afterok:"$job" --chdir "$tmp/logs" \
  --wrap "$bin sim merge $tmp/parts --json > $tmp/merged.json")
# Wait (bounded: 10 minutes) until both jobs have left the queue.
for _ in $(seq 2400); do
  [ -z "$(squeue -h -j "$job,$merge" 2>/dev/null)" ] && break
  sleep 0.25
done
finished=$(date +%s.%N)
if [ -n "$(squeue -h -j "$job,$merge" 2>/dev/null)" ]; then
  echo "campaign-test: the array job did not finish within 10 minutes" >&2
  squeue >&2; exit 1
fi
if [ ! -s "$tmp/merged.json" ]; then
  echo "campaign-test: the merge job wrote nothing; task logs:" >&2
  tail -n 20 "$tmp"/logs/* >&2; exit 1
fi
python3 - "$tmp/single.json" "$tmp/merged.json" "$tasks" "$started" "$submitted" "$finished" <<'PY'
import json, sys, time
single, merged = (json.load(open(p)) for p in sys.argv[1:3])
tasks = int(sys.argv[3])
started, submitted, finished = map(float, sys.argv[4:7])
run = {"seconds", "encounters_per_s", "peak_rss_mib", "flown", "parts"}
strip = lambda r: {k: v for k, v in r.items() if k not in run}
same = strip(single) == strip(merged)
print(json.dumps({
    "tasks": tasks, "parts_merged": merged["parts"], "encounters": merged["encounters"],
    "identical_to_single_run": same, "nmac": merged["nmac"],
    "array_and_merge_wall_s": round(finished - submitted, 2),
    "single_process_s": round(single["seconds"], 2),
    "whole_test_s": round(time.time() - started, 2),
}))
if not same or merged["parts"] != tasks:
    for k in strip(single):
        if single[k] != merged.get(k):
            print(f"differs: {k}: single {single[k]} merged {merged.get(k)}", file=sys.stderr)
    sys.exit(1)
PY
