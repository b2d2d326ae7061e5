# Thesis Ch. 3 as published, where the shared data allows: a U-Net regressing the safety score on the 3-grade
# scale (0 / 0.5 / 1) from a MobileNetV2 encoder with ImageNet weights, MAE loss, Adam 5e-4,
# ReduceLROnPlateau factor 0.1 / patience 4 / min 1e-7, 50 epochs, on ICG (Semantic Drone) and Mid-Air.
# Needs the `smp` extra (docs/install.md) and smp's ImageNet MobileNetV2 weights: fetched by smp on a machine
# with network, or taken from a copied Hugging Face cache with HF_HUB_OFFLINE=1 (docs/models.md). The
# project's machines cannot fetch them, so this config was only smoke-tested here with
# `--set model.kwargs.pretrained=false` (docs/results.md); the shipped comparison uses Lite0
# (configs/compare_regression.yaml).
seed: 0
out_dir: runs/ch3_mobilenetv2
model:
  name: slz-regression
  kwargs: {encoder: "smp:mobilenet_v2", pretrained: true}
loss:
  kwargs: {kind: mae}
data:
  target: scores
  resize_short_px: 256
  crop_px: 224
  augment: true
  train:
    - {dataset: semantic_drone, root: semantic_drone, split: train, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: train, label_map: midair-train, repeat: 3}
  val:
    - {dataset: semantic_drone, root: semantic_drone, split: val, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: val, label_map: midair-train}
train:
  epochs: 50
  batch_size: 8
  optimizer: adam
  lr: 5.0e-4
  weight_decay: 0.0
  plateau: {factor: 0.1, patience: 4, min_lr: 1.0e-7}
  monitor: miou   # validation mIoU of the scores mapped to ranks, as in configs/compare_regression.yaml
