"""Training and evaluation of every model family, from a YAML config (`safeland train`, `safeland evaluate`).

Owns: `datasets/` (readers of the labelled image and detection sets, splits, torch datasets), `settings` and
`config` (the one config loader, per task: safety, detect, forecast), `data` (the image datasets of a config),
`loop` (`Run`: the image models' training loop), `detect` and `forecast` (the detector's data and the
forecaster's own loop), `train` (`train(cfg)`, which dispatches on the task) and `evaluate` (safety models on a
labelled dataset).

May import everything below it: the base modules, `labels`, `sim`, `models`, `static`, `landing`, `dynamic`.
Never `cli`.
"""
