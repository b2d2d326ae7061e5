"""The detector's four classes (thesis Ch. 5.2.1: Person, Small, Medium and Large Vehicle) and the one table
that maps every reader's source class names onto them.

A source name missing from `SOURCE_CLASSES` is dropped by the readers (and counted), never guessed. Names are
compared lower-case with spaces, dashes and underscores removed ("Awning-Tricycle" == "awningtricycle").
"""

from __future__ import annotations

CLASSES: tuple[str, ...] = ("person", "two_wheeler", "vehicle", "large_vehicle")

# source class name -> one of CLASSES. docs/detection.md prints this table; keep the two in step.
SOURCE_CLASSES: dict[str, str] = {
    # people (COCO, ICG person_boxes, SAR beaches, VisDrone pedestrian/people, SDD Pedestrian/Skater)
    "person": "person", "pedestrian": "person", "people": "person", "skater": "person",
    # two-wheelers (COCO bicycle/motorcycle, VisDrone bicycle/motor, AeroScapes bike, SDD Biker)
    "bicycle": "two_wheeler", "bike": "two_wheeler", "motorcycle": "two_wheeler", "motor": "two_wheeler",
    "motorbike": "two_wheeler", "biker": "two_wheeler", "cyclist": "two_wheeler",
    # cars and other road vehicles up to a van (COCO car, VisDrone car/van/tricycles, cats_cars car, SDD Cart)
    "car": "vehicle", "van": "vehicle", "tricycle": "vehicle", "awningtricycle": "vehicle", "cart": "vehicle",
    "vehicle": "vehicle", "pickup": "vehicle",
    # large vehicles (COCO bus/truck, VisDrone bus/truck, SDD Bus)
    "bus": "large_vehicle", "truck": "large_vehicle", "largevehicle": "large_vehicle",
    # our own names map to themselves
    "twowheeler": "two_wheeler",
}


def normalise_name(name: str) -> str:
    """Lower-case, without spaces, dashes or underscores: the key form of `SOURCE_CLASSES`."""
    return "".join(ch for ch in str(name).lower() if ch not in " -_")


def class_id(source_name: str) -> int | None:
    """Index in `CLASSES` of a source class name, or None when the table does not map it."""
    target = SOURCE_CLASSES.get(normalise_name(source_name))
    return None if target is None else CLASSES.index(target)
