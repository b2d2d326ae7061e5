#!/bin/sh
# 5-rank mIoU of a model at several ground scales (issue 21, docs/training.md "Ground scale"): safeland evaluate
# --ground-scale F on each dataset's split with its -train label map (the maps the model was trained on).
# Usage: sh benchmarks/ground_scale_miou.sh [MODEL] [OUTDIR] [SPLIT] [SCALES]
set -e
MODEL=${1:-default}; OUT=${2:-runs/ground_scale}; SPLIT=${3:-val}; SCALES=${4:-"0.5 1 2"}
mkdir -p "$OUT"
for ds in semantic_drone aeroscapes midair; do
  for f in $SCALES; do
    safeland evaluate --model "$MODEL" --dataset $ds --root ../shared/data/$ds --split $SPLIT --threads 1 \
      --label-map $ds-train --ground-scale $f --no-progress --overwrite --json "$OUT/${ds}_${SPLIT}_x$f.json" \
      | sed -n 1,2p
  done
done
