#!/usr/bin/env bash
#SBATCH --job-name=illum
#SBATCH --requeue
#SBATCH --cpus-per-task=1
#SBATCH --output=illum-%A_%a.log
#SBATCH --open-mode=append
# One chunk of frames of the sequence submit.sh describes (its variables come through
# sbatch's default --export=ALL). Exit codes, for Slurm and for whoever reads its
# records: 0 done or skipped, 2 usage/scene error, 65 bad input frames (the others
# written), 69 no usable device or the assigned GPU missing, 74 output I/O error,
# 75 transient device failure (requeued under RequeueExit=75), 143 cancelled.
exec "${ILLUM:-illum}" batch --scene "$ILLUM_SCENE" \
  --input "$ILLUM_INPUT" --frames "$ILLUM_FRAMES" --output "$ILLUM_OUTPUT" \
  --chunk-size "$ILLUM_PER_TASK" --task-index auto --skip-existing --progress human
