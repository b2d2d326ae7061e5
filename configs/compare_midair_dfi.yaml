# Mid-Air only, input mode dfi (Table 4.2 ablation), short low-resolution run.
base: compare.yaml
out_dir: runs/cmp/midair_dfi
model:
  kwargs: {mode: dfi, rgb_encoder: lite0, pretrained: true, head_stride: 8}
loss:
  kwargs: {preset: midair, alpha: 1.0, beta: 1.0}
data:
  train:
    - {dataset: midair, root: midair, split: train, label_map: midair-train}
  val:
    - {dataset: midair, root: midair, split: val, label_map: midair-train}
train:
  batch_size: 4
  max_time_min: 5
  freeze: []            # no pretrained RGB encoder in this mode
