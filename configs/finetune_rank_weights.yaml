# Issue 21 experiment: the shipped model (stage 2) fine-tuned with class-rebalanced loss weights, so that the
# rare very-unsafe and unsafe ground weighs more in the ordinal loss (loss.kwargs.rank_weights, one weight per
# ground-truth rank 0..4; docs/training.md). Same data, working resolution and schedule as
# configs/finetune_ground_scale.yaml without the ground-scale augmentation. Measured on the validation splits
# with `python benchmarks/val_static.py --model MODEL` (pooled mIoU and very-unsafe AMSE per dataset).
#   safeland train configs/finetune_rank_weights.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_rank_weights
loss:
  kwargs:                  # kwargs are replaced whole (safeland.io.deep_merge): the shipped loss's, plus the weights
    preset: aeroscapes
    alpha: 1.0
    beta: 3.0
    rank_weights: [3.0, 2.0, 1.0, 1.0, 1.0]
train:
  init_from: default
  epochs: 12
  lr: 1.0e-4
  threads: 2
  max_time_min: 30
