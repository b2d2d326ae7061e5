# Issue 21 experiment: the two levers of session 11 together, the rank weights made milder. The shipped model
# (stage 2) fine-tuned with ground-scale augmentation (data.ground_scale [0.5, 2.0], as
# configs/finetune_ground_scale.yaml) and class-rebalanced loss weights [2, 1.5, 1, 1, 1] (a very-unsafe pixel
# weighs 2x, an unsafe one 1.5x; [3, 2, 1, 1, 1] cost AeroScapes 0.13 mIoU in configs/finetune_rank_weights.yaml).
# Same data, working resolution and schedule as those two. Measured on the validation splits with
# `python benchmarks/val_static.py --model MODEL` and `sh benchmarks/ground_scale_miou.sh MODEL OUT val "0.5 1 2"`.
#   safeland train configs/finetune_scale_rank.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_scale_rank
data:
  ground_scale: [0.5, 2.0]
loss:
  kwargs:                  # kwargs are replaced whole (safeland.io.deep_merge): the shipped loss's, plus the weights
    preset: aeroscapes
    alpha: 1.0
    beta: 3.0
    rank_weights: [2.0, 1.5, 1.0, 1.0, 1.0]
train:
  init_from: default
  epochs: 12
  lr: 1.0e-4
  threads: 2
  max_time_min: 30
