# Mid-Air only, RGB input, SEG-SLZNet (frozen pretrained encoder, cross-entropy on the 5 ranks): the same data,
# resolution and epochs as compare_midair_or_rgb.yaml (docs/results.md).
#   safeland train configs/compare_midair_seg_rgb.yaml
base: compare_midair_seg_fusion.yaml
out_dir: runs/cmp/midair_seg_rgb
model:
  name: seg-slznet
  kwargs: {mode: rgb, encoder: lite0, pretrained: true}
