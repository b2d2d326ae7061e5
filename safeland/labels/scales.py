"""Safety scales of the thesis.

- Continuous scale (Ch. 3, section 3.2.1): three grades, 0 = unsafe, 1 = moderately safe, 2 = safe, with
  scores 0, 0.5, 1 (stored as 0 / 127 / 255 in 8-bit maps).
- Ordinal scale (Ch. 4, Table 4.1): five ranks 0 = very unsafe (VU) .. 4 = very safe (VS).

Where a dataset's grade is not given in section 3.2.1, it is derived from its rank with `RANK_TO_GRADE`
(VU, U -> unsafe; MS -> moderately safe; S, VS -> safe).
"""

from __future__ import annotations

import numpy as np

from safeland.types import IGNORE, RANK_NAMES

RANK_ABBREVIATIONS = ("VU", "U", "MS", "S", "VS")
GRADE_NAMES = ("unsafe", "moderately_safe", "safe")
GRADE_SCORES = (0.0, 0.5, 1.0)  # score in [0, 1] of grade 0, 1, 2
GRADE_VALUES_8BIT = (0, 127, 255)  # the thesis' grayscale encoding of the three grades
RANK_TO_GRADE = (0, 0, 1, 2, 2)  # VU, U -> unsafe; MS -> moderate; S, VS -> safe
UNSAFE_RANK = 1  # rank given to the Ch. 4 margin band around very unsafe regions

__all__ = [
    "IGNORE", "RANK_NAMES", "RANK_ABBREVIATIONS", "GRADE_NAMES", "GRADE_SCORES", "GRADE_VALUES_8BIT",
    "RANK_TO_GRADE", "UNSAFE_RANK", "scores_to_8bit",
]


def scores_to_8bit(scores: np.ndarray) -> np.ndarray:
    """Scores float (H, W) in [0, 1] -> uint8 (H, W) 0..255 (0.5 -> 127 as in the thesis maps)."""
    s = np.clip(np.asarray(scores, dtype=np.float32), 0.0, 1.0)
    return np.floor(s * 255.0 + 0.25).astype(np.uint8)  # +0.25: 1.0 -> 255, 0.5 -> 127 (not 128)
