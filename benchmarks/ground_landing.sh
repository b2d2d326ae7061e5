#!/bin/sh
# Landing decisions with the photos' ground resolution given (docs/ground_scale.md): the shipped (or given) model on
# one split of both shared datasets at each ground scale, Table 4.1 label maps, the default cautious map (--zooms 1,2).
# Usage: sh benchmarks/ground_landing.sh [MODEL] [OUTDIR] [SPLIT] [SCALES]
# The sets' ground resolution at 1x is the estimate of benchmarks/ground_resolution.py (Semantic Drone 0.0177 m/px
# from its cars; AeroScapes' validation sequence 0.0278 and test sequence 0.0111 from its people).
set -e
MODEL=${1:-default}; OUT=${2:-runs/ground_landing}; SPLIT=${3:-test}; SCALES=${4:-"1 0.5 0.25"}
mkdir -p "$OUT"
for f in $SCALES; do
  for ds in semantic_drone aeroscapes; do
    case "$ds/$SPLIT" in
      semantic_drone/*) gsd=0.0177 ;;
      aeroscapes/val) gsd=0.0278 ;;
      aeroscapes/test) gsd=0.0111 ;;
      *) echo "no ground resolution for $ds/$SPLIT" >&2; exit 2 ;;
    esac
    safeland evaluate-landing --model "$MODEL" --dataset $ds --root ../shared/data/$ds --split "$SPLIT" \
      --backend onnx --threads 1 --no-progress --overwrite --ground-scale $f --gsd-m $gsd \
      --json "$OUT/${ds}_${SPLIT}_x$f.json"
  done
done
