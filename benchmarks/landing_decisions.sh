#!/bin/sh
# Landing-decision benchmark of docs/landing.md ("Results"): the shipped (or given) model on the val and test
# splits of both shared datasets, judged on the Table 4.1 and -train label maps, with the default cautious
# two-resolution map (--zooms 1,2). Usage: sh benchmarks/landing_decisions.sh [MODEL] [OUTDIR] [SPLITS]
set -e
MODEL=${1:-default}; OUT=${2:-runs/landing}; SPLITS=${3:-"val test"}
mkdir -p "$OUT"
for split in $SPLITS; do
  for ds in semantic_drone aeroscapes; do
    for map in "" "-train"; do
      safeland evaluate-landing --model "$MODEL" --dataset $ds --root ../shared/data/$ds --split $split \
        --threads 1 --no-progress --overwrite ${map:+--label-map $ds$map} --json "$OUT/${ds}_${split}${map}.json"
    done
  done
done
