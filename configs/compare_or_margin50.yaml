# OR-SLZNet (asymmetric) trained with the Ch. 4 margin: a 50 px unsafe band around very unsafe regions.
base: compare_or_asym.yaml
out_dir: runs/cmp/or_asym_margin50
data:
  margin_px: 50
