# Shipped per-class forecaster for two-wheelers (safeland/weights/forecast_biker.pt): member 0 of the shipped
# ensemble (forecast_seq2seq.pt) fine-tuned on the SDD training videos' Biker and Skater tracks only, every
# sampling phase (12), rotations, mirror images and a speed scale. Settings chosen on the SDD validation
# videos (all 12 phases, so that the few validation bikers give a few hundred windows); docs/forecast.md,
# "Forecasts by class". Rebuild (from the project root, one core, about a minute):
#   nice -n 10 safeland train configs/forecast_biker.yaml && cp runs/forecast/biker/model.pt safeland/weights/forecast_biker.pt
task: forecast
base: forecast.yaml
out_dir: runs/forecast/biker
train: {epochs: 6, batch_size: 128, lr: 0.0005, init_from: shipped, init_member: 0, mirror: true,
        max_minutes: 8, select: ratio, threads: 1}
data:
  eth_ucy: null
  sdd: {root: ../shared/data/trajectories/sdd, train: train, val: val, phases: 12, val_phases: 12,
        labels: [Biker, Skater]}
