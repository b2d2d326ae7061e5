# SLZ regression (Ch. 3): sigmoid score on the 3-grade scale, MAE loss; mapped to ranks 0/2/4 for the tables.
base: compare.yaml
out_dir: runs/cmp/regression
model:
  name: slz-regression
  kwargs: {encoder: lite0, pretrained: true}
loss:
  kwargs: {kind: mae}
data:
  target: scores
train:
  freeze: [encoder._conv_stem, encoder._bn0, encoder._blocks.0., encoder._blocks.1., encoder._blocks.2.]
