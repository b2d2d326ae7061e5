# Issue 21 experiment: the shipped model (stage 2) fine-tuned with ground-scale augmentation, so that one model
# serves photos taken from half to twice the training altitude. Same data, loss and working resolution as
# stage 2 (configs/finetune_hires.yaml: 384 px short side, 320 px crops); each training item is rescaled by a
# factor drawn log-uniformly in [0.5, 2.0] (docs/training.md, data.ground_scale); a lower learning rate, as
# for a fine-tune of a trained model. Measured on the validation splits at 0.5x / 1x / 2x with
# `sh benchmarks/ground_scale_miou.sh runs/finetune_ground_scale/best.pt OUT val "0.5 1 2"` (docs/training.md).
#   safeland train configs/finetune_ground_scale.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_ground_scale
data:
  ground_scale: [0.5, 2.0]
train:
  init_from: default
  epochs: 12
  lr: 1.0e-4
  threads: 2
  max_time_min: 30
