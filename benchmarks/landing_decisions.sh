#!/bin/sh
# Landing-decision benchmark of docs/landing.md ("Results"): the shipped (or given) model on the val and test
# splits of both shared datasets, judged on the Table 4.1 and -train label maps, with the default cautious
# two-resolution map (--zooms 1,2). Usage: sh benchmarks/landing_decisions.sh [MODEL] [OUTDIR] [SPLITS] [SCALES]
# SCALES: --ground-scale factors (default 1; e.g. "1 0.5 0.25" for the unfamiliar-ground test of issue 21).
# Extra evaluate-landing options in $EXTRA, e.g. EXTRA="--max-disagreement 0.1 --min-confidence 0.8".
set -e
MODEL=${1:-default}; OUT=${2:-runs/landing}; SPLITS=${3:-"val test"}; SCALES=${4:-1}
mkdir -p "$OUT"
for split in $SPLITS; do
  for f in $SCALES; do
    for ds in semantic_drone aeroscapes; do
      for map in "" "-train"; do
        suffix=$([ "$f" = 1 ] && echo "" || echo "_x$f")
        safeland evaluate-landing --model "$MODEL" --dataset $ds --root ../shared/data/$ds --split $split \
          --threads 1 --no-progress --overwrite ${map:+--label-map $ds$map} --ground-scale $f $EXTRA \
          --json "$OUT/${ds}_${split}${map}${suffix}.json"
      done
    done
  done
done
