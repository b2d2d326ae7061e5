"""The photo chain, first half: a photo -> a graded `SafetyMap` (thesis Ch. 3-4).

Owns: `predictor` (`Predictor`: working resolution, tiling, torch or onnxruntime; the multi-resolution and
checked passes that landing decisions read), `merge` (the cautious merge, disagreement and refusal of several
maps of one photo; `CautiousPasses`), `cues` (depth -> flatness, inclination: the DFI input), `mapping` (what
`safeland map` writes for many photos, orthophotos in windows) and `cluster` (the same on Dask).

May import: the base modules, `labels`, `sim`, `models`. Never `landing`, `dynamic`, `training` or `cli`.
"""
