# SEG-SLZNet given the shipped model's second stage (configs/finetune_hires.yaml: 384 px short side, 320 px
# crops, 12 epochs, lr 3e-4), starting from its own stage 1 (configs/compare_seg_default.yaml), so that the
# OR-SLZNet vs SEG-SLZNet comparison in docs/results.md is at an equal budget for both stages:
#   safeland train configs/compare_seg_default.yaml
#   safeland train configs/compare_seg_hires.yaml
base: compare_seg_default.yaml
out_dir: runs/seg_hires
data:
  resize_short_px: 384
  crop_px: 320
train:
  init_from: runs/seg_default/best.pt
  epochs: 12
  lr: 3.0e-4
  threads: 1
  max_time_min: 40
