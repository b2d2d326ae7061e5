# SLZ regression (Ch. 3) without a margin for 5 epochs (no time limit), the baseline of
# configs/compare_regression_gauss.yaml (docs/results.md):
#   safeland train configs/compare_regression_5ep.yaml
base: compare_regression.yaml
out_dir: runs/cmp/regression_5ep
train:
  epochs: 5
  max_time_min: null
