# Leave-one-out model of the earlier ETH/UCY table (6 epochs, ETH/UCY data only; the current table in
# docs/forecast.md uses the shipped recipe: safeland train configs/forecast.yaml --set data.eth_ucy.scene=<scene>):
# trained on the hotel split's train files (all scenes except hotel),
# validated on its val files; evaluate on the held-out scene with
#   safeland evaluate --dataset eth_ucy --root ../shared/data/trajectories/eth_ucy --scene hotel --model runs/forecast/loo_hotel/model.pt
task: forecast
out_dir: runs/forecast/loo_hotel
obs: 8
pred: 12
model: {hidden: 64, embed: 32, layers: 2, dropout: 0.3}
train: {epochs: 6, batch_size: 256, lr: 0.002, teacher_forcing: 0.1, rotate: true, seed: 0, threads: 1,
        max_minutes: 8, loss: mse}
data:
  eth_ucy: {root: ../shared/data/trajectories/eth_ucy, scene: hotel}
