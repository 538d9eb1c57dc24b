#!/usr/bin/env bash
# Render a camera path as a Slurm array job into shared storage, then assemble the video.
#
#   sbatch --array=0-15 docs/slurm_render.sh MODEL PATH OUT
#
# Each task renders every 16th frame (`--shard auto` reads SLURM_ARRAY_TASK_ID and
# SLURM_ARRAY_TASK_COUNT); a re-submitted or requeued task skips the frames already written,
# since each frame is written atomically. The assembly job runs once all tasks have finished:
#
#   sbatch --dependency=afterok:JOBID --wrap "nerfpp video OUT --out OUT/path.mp4 --fps 24"
#
#SBATCH --job-name=nerfpp-render
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --time=02:00:00
#SBATCH --requeue
set -euo pipefail
MODEL=${1:?model file (.safetensors or official .pth)}
PATH_SRC=${2:?camera path (dataset folder, camera_path/, or camera_path.json)}
OUT=${3:?output folder on shared storage}
mkdir -p "$OUT"
nerfpp render --model "$MODEL" --path "$PATH_SRC" --out "$OUT" --shard auto --outputs rgb,depth
