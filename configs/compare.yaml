# Base of the SHORT, LOW-RESOLUTION comparison runs in docs/results.md (not the shipped model):
# 160 px short side, 128 px crops, a fixed wall-time budget per run on the shared 2-core CPU.
# Variants set `base: compare.yaml` and change only what they compare.
seed: 0
out_dir: runs/cmp/or_sym
model:
  name: or-slznet
  kwargs: {mode: rgb, rgb_encoder: lite0, pretrained: true, head_stride: 8}
loss:
  kwargs: {preset: aeroscapes, alpha: 1.0, beta: 1.0}   # symmetric ("DBCE" in the thesis tables)
data:
  levels: 5
  target: ranks
  resize_short_px: 160
  crop_px: 128
  augment: true
  train:
    - {dataset: aeroscapes, root: aeroscapes, split: train, label_map: aeroscapes-train}
    - {dataset: semantic_drone, root: semantic_drone, split: train, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: train, label_map: midair-train, repeat: 3}
  val:
    - {dataset: aeroscapes, root: aeroscapes, split: val, label_map: aeroscapes-train}
    - {dataset: semantic_drone, root: semantic_drone, split: val, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: val, label_map: midair-train}
train:
  epochs: 100
  batch_size: 8
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 1.0e-4
  monitor: miou
  ckpt_every_steps: 50
  threads: 1
  max_time_min: 6
  freeze: [rgb_encoder._conv_stem, rgb_encoder._bn0, rgb_encoder._blocks.0., rgb_encoder._blocks.1., rgb_encoder._blocks.2.]
