# Detector v2 (issue 33): every shared detection set, each training crop resampled to a ground resolution drawn
# log-uniformly from the band the detector is meant to work in (people 8-80 px: 0.00625-0.0625 m/px), fine-tuned
# from the shipped detector. Each entry's gsd_m is the set's estimate (benchmarks/ground_resolution.py).
#   safeland train configs/detect_v2.yaml --out ../runs/detect_v2            # the run's state outside the work tree
#   safeland train configs/detect_v2.yaml --out ../runs/detect_v2 --resume   # continued run after run
base: detect_default.yaml
out_dir: ../runs/detect_v2
data:
  ground_band_m: [0.00625, 0.0625]
  train:
    - {set: semantic_drone, root: semantic_drone, split: train, gsd_m: 0.0177}
    - {set: cats_cars, root: detection/cats_cars, split: train, gsd_m: 0.0479}
    - {set: car_lot, root: detection/car_lot, split: train, gsd_m: 0.0474}
    - {set: sar_beaches, root: detection/sar_beaches, split: train, vflip: false, repeat: 3, gsd_m: 0.0200}
    - {set: tiny_people, root: detection/tiny_people, split: train, vflip: false, repeat: 2, gsd_m: 0.16}
    - {set: aeroscapes, root: aeroscapes, split: train, gsd_m: 0.015}
  val:
    - {set: semantic_drone, root: semantic_drone, split: val}
    - {set: cats_cars, root: detection/cats_cars, split: val}
    - {set: car_lot, root: detection/car_lot, split: val}
    - {set: sar_beaches, root: detection/sar_beaches, split: val}
    - {set: tiny_people, root: detection/tiny_people, split: val}
    - {set: aeroscapes, root: aeroscapes, split: val}
train:
  init_from: safeland/weights/detector.pt
  epochs: 200              # the long schedule: continued with --resume session after session
  steps_per_epoch: 100
  lr: 3.0e-4
  max_time_min: 60         # one session's share; --resume continues from last.pt
  ckpt_every_steps: 20
val:
  every_epochs: 2
