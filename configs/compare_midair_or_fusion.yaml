# Mid-Air only, the thesis' fusion input (RGB + depth, flatness, inclination), OR-SLZNet with the shipped
# model's asymmetric loss (alpha 1, beta 3), 256 px short side, 40 epochs: one side of the Mid-Air
# OR-SLZNet vs SEG-SLZNet comparison in docs/results.md (the other: compare_midair_seg_fusion.yaml).
#   safeland train configs/compare_midair_or_fusion.yaml
base: compare.yaml
out_dir: runs/cmp/midair_or_fusion
model:
  kwargs: {mode: fusion, rgb_encoder: lite0, pretrained: true, head_stride: 8}
loss:
  kwargs: {preset: midair, alpha: 1.0, beta: 3.0}
data:
  resize_short_px: 256
  crop_px: 224
  train:
    - {dataset: midair, root: midair, split: train, label_map: midair-train}
  val:
    - {dataset: midair, root: midair, split: val, label_map: midair-train}
train:
  epochs: 40
  batch_size: 4
  max_time_min: null
