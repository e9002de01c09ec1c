#!/usr/bin/env bash
# Shades a frame sequence as a Slurm job array: one task per chunk of frames, each task
# an `illum batch --task-index auto` that finds its chunk from SLURM_ARRAY_TASK_ID.
#
#   examples/slurm/submit.sh SCENE.json 'gbuffer/f.####.exr' 1001-1100 'lit/f.####.exr' \
#       [FRAMES_PER_TASK [SBATCH_ARGS...]]
#
# Put `RequeueExit=75` in slurm.conf: a task that exits 75 (a lost device, out of device
# memory) is then requeued, and its retry skips the frames it had finished
# (--skip-existing). On GPU nodes pass `--gres=gpu:1`: `--device auto` follows the
# CUDA_VISIBLE_DEVICES Slurm sets, and a task whose GPU is missing exits 69 instead of
# shading on the CPU. ILLUM names the executable (default: illum on PATH).
set -euo pipefail
if [ $# -lt 4 ]; then
  sed -n '2,12p' "$0"
  exit 2
fi
scene=$1 input=$2 frames=$3 output=$4
per_task=${5:-10}
shift $(($# < 5 ? 4 : 5))
ILLUM=${ILLUM:-illum}
# The chunks are counted by illum itself, so the array always matches its shards.
n=$("$ILLUM" batch --input "$input" --frames "$frames" --output "$output" \
  --chunk-size "$per_task" --task-count)
export ILLUM ILLUM_SCENE=$scene ILLUM_INPUT=$input ILLUM_FRAMES=$frames \
  ILLUM_OUTPUT=$output ILLUM_PER_TASK=$per_task
exec sbatch --array="0-$((n - 1))" "$@" "$(dirname "$0")/illum-task.sbatch"
