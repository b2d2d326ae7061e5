# SEG-SLZNet baseline (frozen pretrained encoder, cross-entropy on the 5 ranks), otherwise as compare.yaml.
base: compare.yaml
out_dir: runs/cmp/seg
model:
  name: seg-slznet
  kwargs: {mode: rgb, encoder: lite0, pretrained: true}
loss:
  kwargs: {}
train:
  freeze: []            # SEG-SLZNet freezes its own encoders
