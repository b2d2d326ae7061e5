# Issue 21 candidate (session 12): the shipped model (stage 2) fine-tuned with milder class-rebalanced loss weights
# than configs/finetune_rank_weights.yaml: [2, 1.5, 1, 1, 1] (a very-unsafe pixel weighs 2x, an unsafe one 1.5x;
# loss.kwargs.rank_weights, one weight per ground-truth rank 0..4; docs/training.md). Same data, working resolution
# and schedule as configs/finetune_ground_scale.yaml without the ground-scale augmentation (12 epochs, 30 min cap).
# Measured on the validation splits with `python benchmarks/val_static.py --model MODEL` (docs/training.md).
#   safeland train configs/finetune_rank_mild.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_rank_mild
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
