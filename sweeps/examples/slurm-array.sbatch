#!/bin/bash
# A campaign as a Slurm job array: each array task runs a chunk of CHUNK consecutive trials
# with `rsm-hil sweep run --index` into its own results file (appended and resumable: a
# requeued task skips the trials it already wrote). Plan first, then submit with the
# number of chunks, e.g. for 576 trials and CHUNK=16 (36 tasks, 0..35):
#
#   rsm-hil sweep plan sweeps/examples/mismatch.toml --out trials.jsonl
#   sbatch --array=0-35 sweeps/examples/slurm-array.sbatch trials.jsonl
#
# and merge when all are done (sorted by index; whatever is missing runs locally):
#
#   cat results/results-*.jsonl > results.jsonl
#   rsm-hil sweep run trials.jsonl --jobs 4 --out results.jsonl
#
# One trial per array task (CHUNK=1, --index $SLURM_ARRAY_TASK_ID) also works, but a trial
# takes about 0.1-0.3 s and a task's start costs the scheduler more than that.
#SBATCH --job-name=rsm-sweep
#SBATCH --cpus-per-task=1
#SBATCH --mem=1G
#SBATCH --time=00:30:00
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail
TRIALS=${1:?usage: sbatch --array=0-K slurm-array.sbatch TRIALS}
CHUNK=${CHUNK:-16}
RSM_HIL=${RSM_HIL:-rsm-hil}
TOTAL=$(grep -c . "$TRIALS")
ID=$SLURM_ARRAY_TASK_ID
mkdir -p results
first=$((ID * CHUNK))
last=$((first + CHUNK - 1 < TOTAL - 1 ? first + CHUNK - 1 : TOTAL - 1))
for ((i = first; i <= last; i++)); do
    "$RSM_HIL" sweep run "$TRIALS" --index "$i" --out "results/results-$ID.jsonl"
done
