# Shipped default seq2seq forecaster (safeland/weights/forecast_seq2seq.pt): 8 observed -> 12 predicted at
# 2.5 fps, trained on the train portions of all ETH/UCY scenes and the SDD train videos, in metres.
# The shipped file is an ensemble of this config trained with seeds 0, 1, 2 (run from the project root):
#   for s in 0 1 2; do safeland train configs/forecast.yaml --set train.seed=$s --out runs/forecast/default_s$s; done
#   safeland forecast-ensemble runs/forecast/default_s{0,1,2}/model.pt --out runs/forecast/default_ens/model.pt
# loss l2 (mean displacement) rather than the thesis' mse: chosen on validation ADE (0.454 vs 0.461 m for mse,
# 16 epochs; see docs/forecast.md). `--loss mse` trains the thesis variant. select: ratio keeps the epoch with
# the best mean of the ETH/UCY and SDD validation ADE / constant-velocity ratios (SDD's 419 validation windows
# would otherwise hardly count next to ETH/UCY's 5,521). heading_frame: each track is predicted in its own
# direction-of-travel frame (exactly rotation-invariant); chosen on validation (select score 0.936 vs 0.942).
# neighbours / neighbour_radius_m / social_rollout: the model also sees up to 8 other agents within 2 m of the
# last observed point, re-seen from the agent's predicted state at every step (fourth session); speed_scale:
# windows walked 0.8-1.2x as fast. Chosen on validation (seed 0: select score 0.916 vs 0.937; docs/forecast.md).
task: forecast
out_dir: runs/forecast/default
obs: 8
pred: 12
model: {hidden: 64, embed: 32, layers: 2, dropout: 0.3, heading_frame: true,
        neighbours: 8, neighbour_radius_m: 2.0, social_rollout: true}
train: {epochs: 16, batch_size: 256, lr: 0.002, teacher_forcing: 0.1, rotate: true, seed: 0, threads: 1,
        max_minutes: 40, loss: l2, select: ratio, speed_scale: [0.8, 1.2]}
data:
  eth_ucy: {root: ../shared/data/trajectories/eth_ucy, scene: all}
  sdd: {root: ../shared/data/trajectories/sdd, train: train, val: val, phases: 4}
