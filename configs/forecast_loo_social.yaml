# Leave-one-out ETH/UCY model with the shipped forecaster's settings (configs/forecast.yaml: social input,
# heading frame, speed scale, l2, 16 epochs), trained on ETH/UCY data only (the held-out scene's leave-one-out
# train/val files; no SDD). Chosen over the mixed ETH/UCY + SDD recipe for the leave-one-out table on the
# leave-one-out validation files (better for all five scenes; docs/forecast.md). One run per scene:
#   safeland train configs/forecast_loo_social.yaml --set data.eth_ucy.scene=<scene> --out runs/forecast/loo_social_<scene>
task: forecast
out_dir: runs/forecast/loo_social
obs: 8
pred: 12
model: {hidden: 64, embed: 32, layers: 2, dropout: 0.3, heading_frame: true,
        neighbours: 8, neighbour_radius_m: 2.0, social_rollout: true}
train: {epochs: 16, batch_size: 256, lr: 0.002, teacher_forcing: 0.1, rotate: true, seed: 0, threads: 1,
        max_minutes: 40, loss: l2, select: ratio, speed_scale: [0.8, 1.2]}
data:
  eth_ucy: {root: ../shared/data/trajectories/eth_ucy, scene: eth}
