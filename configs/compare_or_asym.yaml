# OR-SLZNet with the asymmetric rank cost (alpha 1, beta 3), otherwise as compare.yaml.
base: compare.yaml
out_dir: runs/cmp/or_asym
loss:
  kwargs: {preset: aeroscapes, alpha: 1.0, beta: 3.0}
