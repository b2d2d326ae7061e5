# The thesis' window (15 observed -> 8 predicted at 2.5 fps), otherwise as configs/forecast.yaml (one seed):
#   safeland train configs/forecast_15_8.yaml
#   safeland evaluate --dataset sdd --root ../shared/data/trajectories/sdd --scene test --obs 15 --pred 8 \
#       --model runs/forecast/w15_8/model.pt
task: forecast
out_dir: runs/forecast/w15_8
obs: 15
pred: 8
model: {hidden: 64, embed: 32, layers: 2, dropout: 0.3}
train: {epochs: 16, batch_size: 256, lr: 0.002, teacher_forcing: 0.1, rotate: true, seed: 0, threads: 1,
        max_minutes: 30, loss: l2, select: ratio}
data:
  eth_ucy: {root: ../shared/data/trajectories/eth_ucy, scene: all}
  sdd: {root: ../shared/data/trajectories/sdd, train: train, val: val, phases: 4}
