# Leave-one-out model for the ETH/UCY table: trained on the zara2 split's train files (all scenes except zara2),
# validated on its val files; evaluate on the held-out scene with
#   safeland forecast-eval --dataset eth_ucy --root ../shared/data/trajectories/eth_ucy --scene zara2 --model runs/forecast/loo_zara2/model.pt
out: runs/forecast/loo_zara2
obs: 8
pred: 12
model: {hidden: 64, embed: 32, layers: 2, dropout: 0.3}
train: {epochs: 6, batch_size: 256, lr: 0.002, teacher_forcing: 0.1, rotate: true, seed: 0, threads: 1,
        max_minutes: 8, loss: mse}
data:
  eth_ucy: {root: ../shared/data/trajectories/eth_ucy, scene: zara2}
