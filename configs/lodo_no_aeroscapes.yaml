# Leave-one-dataset-out test of the refusal on unfamiliar ground (issue 21, docs/landing.md): a small model
# trained on Semantic Drone + Mid-Air only, then landed on AeroScapes, which it has never seen (another
# camera, altitude and terrain). AeroScapes is in neither data.train nor data.val, so nothing is chosen on it.
#   safeland train configs/lodo_no_aeroscapes.yaml                          # ~15-25 min on one CPU core
#   safeland evaluate-landing --model runs/lodo_no_aeroscapes/best.pt --dataset aeroscapes \
#       --root ../shared/data/aeroscapes --split test --threads 1 [--ground-scale 0.5] [--max-disagreement T]
# Same recipe as stage 1 of the shipped model (configs/default.yaml: ImageNet Lite0, stem and first three
# blocks frozen, 256 px short side, 224 px crops, asymmetric loss), fewer epochs. Ground-scale augmentation
# is off so that the test measures the refusal alone; --set data.ground_scale=[0.25,2.0] trains the variant.
base: default.yaml
out_dir: runs/lodo_no_aeroscapes
data:
  train:
    - {dataset: semantic_drone, root: semantic_drone, split: train, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: train, label_map: midair-train, repeat: 3}
  val:
    - {dataset: semantic_drone, root: semantic_drone, split: val, label_map: semantic_drone-train}
    - {dataset: midair, root: midair, split: val, label_map: midair-train}
train:
  epochs: 12
  threads: 1
  max_time_min: 30
