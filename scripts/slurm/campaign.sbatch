#!/usr/bin/env bash
# One campaign as a Slurm array job: task I of the array flies shard I of N
# (`sim campaign --shard auto/N`, I from SLURM_ARRAY_TASK_ID) and writes its part file to
# $OUT, a directory every node can write. Merge when all tasks are done:
#   sbatch --dependency=afterok:JOBID --wrap "px4-cas sim merge $OUT --json > $OUT/merged.json"
#
# Usage (N shards, indices 0..N-1, N defaults to the array's task count):
#   OUT=/shared/campaign CAMPAIGN="--scenario random --controller mcvi --encounters 1000000000" \
#     sbatch --array=0-63 scripts/slurm/campaign.sbatch
# Optional: PX4_CAS (the binary, default px4-cas on PATH), SHARDS (N).
#
#SBATCH --job-name=px4-cas-campaign
#SBATCH --cpus-per-task=1
#SBATCH --output=px4-cas-campaign-%A_%a.out
set -euo pipefail
: "${OUT:?set OUT to the directory for the part files (shared by every node)}"
: "${CAMPAIGN:?set CAMPAIGN to the sim campaign options, e.g. --scenario random --controller mcvi --encounters 1000000}"
: "${SLURM_ARRAY_TASK_ID:?submit this with sbatch --array=0-(N-1)}"
shards=${SHARDS:-$SLURM_ARRAY_TASK_COUNT}
# shellcheck disable=SC2086 # CAMPAIGN is a list of options
exec "${PX4_CAS:-px4-cas}" sim campaign $CAMPAIGN --threads "${SLURM_CPUS_PER_TASK:-1}" \
  --shard "auto/$shards" --out "$OUT" --json
