"""Safety labels: scales, dataset label maps, class mask -> ranks / scores, safety margins.

Public API (used by datasets, training, metrics):
    RANK_NAMES, GRADE_SCORES, LabelClass, LabelMap, LABEL_MAPS, get_label_map, to_ranks, to_scores,
    apply_unsafe_band (Ch. 4 margin), gaussian_margin (Ch. 3 margin), class_pixels (one class' pixels).

May import: the base modules (`types`, `errors`, `io`) only.
"""

from safeland.labels.convert import (
    apply_unsafe_band,
    class_pixels,
    gaussian_margin,
    margin_px_from_m,
    pack_rgb,
    to_ranks,
    to_scores,
)
from safeland.labels.labelmap import (
    LABEL_MAPS,
    LabelClass,
    LabelMap,
    get_label_map,
    load_label_map_file,
    parse_label_map,
)
from safeland.labels.scales import (
    GRADE_NAMES,
    GRADE_SCORES,
    GRADE_VALUES_8BIT,
    IGNORE,
    RANK_ABBREVIATIONS,
    RANK_NAMES,
    RANK_TO_GRADE,
    UNSAFE_RANK,
    scores_to_8bit,
)

__all__ = [
    "RANK_NAMES", "RANK_ABBREVIATIONS", "GRADE_NAMES", "GRADE_SCORES", "GRADE_VALUES_8BIT", "RANK_TO_GRADE",
    "UNSAFE_RANK", "IGNORE", "LabelClass", "LabelMap", "LABEL_MAPS", "get_label_map", "load_label_map_file",
    "parse_label_map", "to_ranks", "to_scores", "apply_unsafe_band", "class_pixels", "gaussian_margin", "margin_px_from_m",
    "pack_rgb", "scores_to_8bit",
]
