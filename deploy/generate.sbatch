#!/bin/bash
# A training set as a Slurm array: each task makes its shard (lychee-sim reads SLURM_ARRAY_TASK_ID and
# SLURM_ARRAY_TASK_COUNT), then a dependent job merges the shards' records into the set-level files.
#
#   OUT=/shared/sets/lychee-10k COUNT=10000 sbatch deploy/generate.sbatch
#   OUT=... COUNT=... sbatch --array=0-2 --cpus-per-task=2 deploy/generate.sbatch    # options override these
#
# OUT must be on a filesystem every node sees. Keep the array contiguous (A-B without a step). A failed,
# cancelled or preempted task is requeued, not resubmitted (a new one-task array would be shard 0 of 1):
#
#   scontrol requeue <array job id>_<task>
#
# it skips the scenes it already finished, and submits one more merge after itself.
# tests/slurm_cluster.rs runs this file, unchanged, on a one-node cluster (docs/datasets.md, "Clusters").
#SBATCH --job-name=lychee-generate
#SBATCH --array=0-15
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=12:00:00
#SBATCH --output=lychee-generate-%A_%a.log
set -euo pipefail
: "${OUT:?set OUT to the folder of the set}"
: "${COUNT:=1000}"
SEED="${SEED:-2023}"
BIN="${LYCHEE_SIM:-lychee-sim}"

# One hand-eye cache per node-local disk is fine; results do not depend on it.
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
"$BIN" generate --count "$COUNT" --seed "$SEED" --out "$OUT" --no-progress

# The last task to finish is not known in advance: task min submits the merge after the whole array. `afterany`,
# not `afterok`: Slurm marks an array failed for good once a task fails, even after a requeue succeeds, so an
# `afterok` merge would wait forever; `merge` itself refuses, writing nothing, while a shard is missing. A
# requeued task submits one more merge after itself; `singleton` (one merge job name per array) keeps two
# merges from running at once.
merge_name="lychee-merge-${SLURM_ARRAY_JOB_ID}"
if [ "${SLURM_RESTART_COUNT:-0}" -gt 0 ]; then
    after="${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}"
elif [ "${SLURM_ARRAY_TASK_ID}" = "${SLURM_ARRAY_TASK_MIN:-0}" ]; then
    after="${SLURM_ARRAY_JOB_ID}"
else
    exit 0
fi
sbatch --dependency="afterany:${after},singleton" --job-name="$merge_name" --time=01:00:00 \
    --output=lychee-merge-%j.log --wrap="$BIN merge --out '$OUT'"
