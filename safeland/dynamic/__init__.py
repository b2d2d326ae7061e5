"""The video chain (thesis Ch. 5): frames -> camera motion -> agents -> tracks -> forecasts -> corridors.

Its stages, each importing only earlier ones: `egomotion` (homographies between frames), `detect` (people and
vehicles), `track` (identities, camera-motion compensated), `forecast` (where each agent goes), `corridors`
(forecasts drawn into a static `SafetyMap`), and `video` (`VideoSafety`: the one wiring of them all, with the
static map and the landing site, frame by frame).

May import: the base modules, `labels`, `sim`, `models`, `static` and `landing` (the video chain ends in the
same landing decision as the photo chain). Never `training` or `cli`.
"""
