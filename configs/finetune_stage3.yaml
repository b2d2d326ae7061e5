# Stage 3 candidate for the shipped default model: stage 2 (the shipped file) trained 24 more epochs at the
# same 384 px working resolution, because stage 2's validation mIoU was still rising when it stopped at
# epoch 12 (learning rate never reduced). docs/results.md says whether it was shipped.
#   safeland train configs/finetune_stage3.yaml
base: finetune_hires.yaml
out_dir: runs/finetune_stage3
train:
  init_from: default
  epochs: 24
  lr: 3.0e-4
  plateau: {factor: 0.3, patience: 3, min_lr: 1.0e-6}
  threads: 1
  max_time_min: 75
