# Candidate stage 3 for the shipped default model: the shipped file (stage 2, trained at 384 px and run at
# 448 px) fine-tuned at its 448 px working resolution (384 px crops), lr 1e-4, so that training and inference
# see the same scale. Adopted only if pooled validation mIoU beats the shipped 0.727 (at 448 px) by more than
# the epoch-to-epoch noise (0.01) with no dataset's validation mIoU lower; docs/results.md says what happened.
#   safeland train configs/finetune_448.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_448
data:
  resize_short_px: 448
  crop_px: 384
train:
  init_from: default
  epochs: 10
  lr: 1.0e-4
  plateau: {factor: 0.3, patience: 3, min_lr: 1.0e-6}
  threads: 1
  max_time_min: 60
