# Mid-Air only, fusion input, SEG-SLZNet (frozen pretrained encoders, cross-entropy on the 5 ranks), same data,
# resolution and epochs as compare_midair_or_fusion.yaml (docs/results.md):
#   safeland train configs/compare_midair_seg_fusion.yaml
base: compare_midair_or_fusion.yaml
out_dir: runs/cmp/midair_seg_fusion
model:
  name: seg-slznet
  kwargs: {mode: fusion, encoder: lite0, pretrained: true}
loss:
  kwargs: {}
train:
  freeze: []
