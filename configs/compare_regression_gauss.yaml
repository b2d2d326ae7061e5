# SLZ regression (Ch. 3) trained with the Ch. 3 Gaussian safety margin: the 3-grade training targets are
# blurred with a Gaussian of std 25 px (in the original masks: ~0.5 m at 2 cm/px; the thesis gives no size),
# and only safe pixels take the blurred value, so safe ground ramps down near unsafe and moderate structures.
# Compared with configs/compare_regression_5ep.yaml (same budget, no margin) in docs/results.md:
#   safeland train configs/compare_regression_gauss.yaml
base: compare_regression_5ep.yaml
out_dir: runs/cmp/regression_gauss
data:
  margin_sigma_px: 25
