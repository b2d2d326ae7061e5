"""Dataset readers: find image / mask / depth files on disk and split them by sequence.

Each reader takes the dataset root, detects which on-disk layout it holds (the team's shared copies or the
official downloads) and lists `Sample` records. `reader.samples(split)` returns one split; see
`safeland.training.datasets.splits` and docs/datasets.md for how splits are made.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from safeland.errors import SafelandError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
MASK_EXTS = (".png", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Sample:
    """One frame of a dataset.

    Attributes:
        image_path: the RGB photo.
        mask_path: the class mask (ids or colours), or None for unlabelled frames.
        depth_path: metric depth map (Mid-Air: float16 bits in a 16-bit PNG, metres), or None.
        disparity_path: stereo disparity (Mid-Air: float16 bits in a 16-bit PNG), or None.
        sequence: video sequence / flight id that the split keeps together, or None when unknown.
        frame: frame id inside the sequence (a string, as in the file name).
        dataset: reader name ("aeroscapes", "semantic_drone", ...).
        hfov_deg: horizontal field of view of the camera in degrees, when the dataset documents it.
        pitch_deg: camera optical axis from nadir in degrees (0 = looking down, 90 = level), used to
            express the zenith in camera coordinates for the inclination cue.
    """

    image_path: Path
    mask_path: Path | None
    depth_path: Path | None = None
    disparity_path: Path | None = None
    sequence: str | None = None
    frame: str = ""
    dataset: str = ""
    hfov_deg: float | None = None
    pitch_deg: float = 0.0

    @property
    def id(self) -> str:
        """Unique, file-name-safe id inside the dataset ('<sequence>_<frame>' or the image stem)."""
        if self.sequence and self.frame:
            return f"{self.sequence}_{self.frame}".replace("/", "-")
        return self.image_path.stem

    @property
    def has_depth(self) -> bool:
        return self.depth_path is not None or self.disparity_path is not None


def _files(folder: Path, exts: Iterable[str]) -> dict[str, Path]:
    """stem -> path of the files in `folder` with one of `exts` (case-insensitive)."""
    exts = tuple(e.lower() for e in exts)
    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in exts and not p.name.startswith("."):
            out.setdefault(p.stem, p)
    return out


def _names_match(folder: Path, pattern: str) -> bool:
    """True when the first image file in `folder` has a stem matching `pattern` (tells apart the shared
    AeroScapes '<seq>_<frame>' and Mid-Air '<climate>_<traj>_<frame>' copies, which share folder names)."""
    rx = re.compile(pattern)
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in IMAGE_EXTS:
            return bool(rx.match(p.stem))
    return False


def _pair(images: dict[str, Path], masks: dict[str, Path], where: str) -> list[tuple[str, Path, Path]]:
    common = sorted(set(images) & set(masks))
    if not common:
        raise SafelandError(f"{where}: no image has a mask with the same file name; check the folders")
    return [(stem, images[stem], masks[stem]) for stem in common]


class Reader:
    """Base class: a dataset root, its detected layout and its samples.

    Subclasses set `name`, `default_label_map` and implement `_detect()` (returns the layout name or None)
    and `_list()` (returns all samples). `LAYOUTS` describes each layout for error messages.
    """

    name = ""
    default_label_map: str | None = None
    LAYOUTS: dict[str, str] = {}

    def __init__(self, root: str | os.PathLike, label_map: str | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise SafelandError(f"root {self.root}: no such folder; give the {self.name} dataset folder")
        self.layout = self._detect()
        if self.layout is None:
            expected = "; ".join(f"{k}: {v}" for k, v in self.LAYOUTS.items())
            raise SafelandError(f"root {self.root}: not a recognised {self.name} layout; expected {expected}")
        if label_map is not None:
            self.default_label_map = label_map
        self._all: list[Sample] | None = None

    def _detect(self) -> str | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _list(self) -> list[Sample]:  # pragma: no cover - abstract
        raise NotImplementedError

    def all_samples(self) -> list[Sample]:
        if self._all is None:
            samples = self._list()
            if not samples:
                raise SafelandError(f"root {self.root}: the {self.name} folders hold no image/mask pairs")
            self._all = sorted(samples, key=lambda s: (s.sequence or "", s.frame, str(s.image_path)))
        return list(self._all)

    def samples(self, split: str = "all", scheme: str = "sequence", seed: int = 0) -> list[Sample]:
        """The samples of one split.

        Args:
            split: "train", "val", "test" or "all".
            scheme: "sequence" (default: whole sequences/flights/id blocks per split, see docs/datasets.md),
                "random" (the thesis' random 80/10/10 frame split; correlated frames leak across splits)
                "official" (the dataset's own lists, where the layout has them) or "fold:F/N" (cross-validation
                fold F of N over whole groups).
            seed: shuffling seed of the "random" scheme.
        """
        from safeland.training.datasets.splits import split_samples
        return split_samples(self, split, scheme=scheme, seed=seed)

    def group_of(self, sample: Sample) -> str:
        """The unit that a split keeps whole (the sequence; the frame itself when there is none)."""
        return sample.sequence or sample.id

    def split_of(self, sample: Sample) -> str:
        """Split of one sample under the "sequence" scheme (subclasses with fixed tables override)."""
        table = getattr(self, "_group_table", None)
        if table is None:
            from safeland.training.datasets.splits import hashed_group_split
            table = self._group_table = hashed_group_split(self.all_samples(), key=self.group_of)
        return table[self.group_of(sample)]

    def official_split(self, sample: Sample) -> str | None:
        """Split of a sample in the dataset's own lists, or None when the layout has none."""
        return None

    def __len__(self) -> int:
        return len(self.all_samples())

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, layout={self.layout!r})"


# ---------------------------------------------------------------------------------------------------
class AeroScapesReader(Reader):
    """AeroScapes: `images/ + masks/` (shared copy) or `JPEGImages/ + SegmentationClass/ + ImageSets/`.

    File names are `<sequence>_<frame>`; masks hold class ids 0..11 (grayscale or palette PNG).
    """

    name = "aeroscapes"
    default_label_map = "aeroscapes"
    LAYOUTS = {"shared": "images/*.jpg + masks/*.png",
               "official": "JPEGImages/*.jpg + SegmentationClass/*.png (+ ImageSets/trn.txt, val.txt)"}
    # Fixed assignment of the four sequences in the shared copy (frames): see docs/datasets.md.
    FIXED_SPLITS = {"040001": "train", "200002": "train", "041007": "val", "001101": "test"}

    def _detect(self):
        if (self.root / "JPEGImages").is_dir() and (self.root / "SegmentationClass").is_dir():
            return "official"
        if (self.root / "images").is_dir() and (self.root / "masks").is_dir() and \
                _names_match(self.root / "images", r"^\d+_\d+$"):
            return "shared"
        return None

    def _dirs(self) -> tuple[Path, Path]:
        if self.layout == "official":
            return self.root / "JPEGImages", self.root / "SegmentationClass"
        return self.root / "images", self.root / "masks"

    def _list(self):
        img_dir, mask_dir = self._dirs()
        out = []
        for stem, img, mask in _pair(_files(img_dir, IMAGE_EXTS), _files(mask_dir, MASK_EXTS), str(self.root)):
            seq, _, frame = stem.rpartition("_")
            out.append(Sample(img, mask, sequence=seq or None, frame=frame if seq else stem, dataset=self.name))
        return out

    def split_of(self, sample):
        seq = sample.sequence or sample.id
        if seq in self.FIXED_SPLITS:
            return self.FIXED_SPLITS[seq]
        return super().split_of(sample)

    def official_split(self, sample):
        lists = getattr(self, "_official_lists", None)
        if lists is None:
            lists = {}
            for split, fname in (("train", "trn.txt"), ("val", "val.txt")):
                p = self.root / "ImageSets" / fname
                if p.is_file():
                    for line in p.read_text().split():
                        lists[line.strip()] = split
            self._official_lists = lists
        return lists.get(sample.image_path.stem)


# ---------------------------------------------------------------------------------------------------
class SemanticDroneReader(Reader):
    """ICG / TU Graz Semantic Drone Dataset (ids NNN, no sequence ids; split by contiguous id blocks).

    Layouts: shared `images/ + label_images/` (RGB); official `training_set/images/ +
    training_set/gt/semantic/label_images/` (RGB); Kaggle `original_images/ + label_images_semantic/` (ids)
    found at the root or one or two folders below it.
    """

    name = "semantic_drone"
    default_label_map = "semantic_drone"
    LAYOUTS = {"shared": "images/*.jpg + label_images/*.png (RGB)",
               "official": "training_set/images/ + training_set/gt/semantic/label_images/ (RGB)",
               "kaggle": "original_images/ + label_images_semantic/ (class ids)"}
    BLOCK = 10  # ids [100k, 100k+80) train, [+80, +90) val, [+90, +100) test: blocks of 10 consecutive ids

    def _detect(self):
        candidates = [self.root] + [p for p in sorted(self.root.glob("*")) if p.is_dir()] + \
                     [p for p in sorted(self.root.glob("*/*")) if p.is_dir()]
        for base in candidates:
            if (base / "training_set" / "images").is_dir() and \
                    (base / "training_set" / "gt" / "semantic" / "label_images").is_dir():
                self._img, self._mask = base / "training_set/images", base / "training_set/gt/semantic/label_images"
                return "official"
            if (base / "original_images").is_dir() and (base / "label_images_semantic").is_dir():
                self._img, self._mask = base / "original_images", base / "label_images_semantic"
                return "kaggle"
            if (base / "images").is_dir() and (base / "label_images").is_dir():
                self._img, self._mask = base / "images", base / "label_images"
                return "shared"
        return None

    def _list(self):
        out = []
        for stem, img, mask in _pair(_files(self._img, IMAGE_EXTS), _files(self._mask, MASK_EXTS), str(self.root)):
            out.append(Sample(img, mask, sequence=None, frame=stem, dataset=self.name))
        return out

    def split_of(self, sample):
        m = re.search(r"\d+", sample.image_path.stem)
        if m is None:
            return super().split_of(sample)
        pos = int(m.group()) % (10 * self.BLOCK)
        return "train" if pos < 8 * self.BLOCK else "val" if pos < 9 * self.BLOCK else "test"


# ---------------------------------------------------------------------------------------------------
def _midair_flight_group(climate: str, traj: str) -> str:
    """Split group of a Mid-Air flight.

    Mid-Air renders the same trajectory in several climates: trajectory x001 of the Kite map exists as
    sunny 0001, sunset 1001, foggy 2001 and cloudy 3001 (same places, other weather; checked on the shared
    frames cloudy_3001 / foggy_2001); the PLE map's fall 4xxx, spring 5xxx and winter 6xxx likewise.
    Keeping each group in one split stops the same scene leaking from train to test.
    """
    try:
        t = int(traj)
    except ValueError:
        return f"{climate}_{traj}"
    world = "kite" if t < 4000 else "ple"
    return f"{world}-{t % 1000:03d}"


class MidAirReader(Reader):
    """Mid-Air: shared `images/ masks/ disparity/` or the official `<climate>/color_left/trajectory_NNNN/`.

    Shared names are `<climate>_<traj>_<frame>`; the official layout has `segmentation/`, `depth/` and
    `stereo_disparity/` beside `color_left/`. Camera: 1024x1024, 90 degrees horizontal field of view.
    """

    name = "midair"
    default_label_map = "midair"
    HFOV_DEG = 90.0
    PITCH_DEG = 90.0  # Mid-Air's camera looks forward (level), not down
    LAYOUTS = {"shared": "images/*.jpeg + masks/*.png (+ disparity/*.png)",
               "official": "<climate>/color_left/trajectory_NNNN/*.JPEG + <climate>/segmentation/trajectory_NNNN/ "
                           "(+ depth/, stereo_disparity/)"}

    def __init__(self, root, label_map: str | None = None) -> None:
        super().__init__(root, label_map=label_map)
        if self.layout == "official" and label_map is None:
            # The official segmentation PNGs use Mid-Air's own class ids, not the 9-class ordering of the
            # built-in 'midair' map (which describes the converted shared copy): ask for a map explicitly.
            self.default_label_map = None

    def _detect(self):
        if (self.root / "images").is_dir() and (self.root / "masks").is_dir() and \
                _names_match(self.root / "images", r"^[a-z]+_\d+_\d+$"):
            return "shared"
        if list(self.root.glob("color_left/trajectory_*")) or list(self.root.glob("*/color_left/trajectory_*")) or \
                list(self.root.glob("*/*/color_left/trajectory_*")):
            return "official"
        return None

    def _list(self):
        if self.layout == "shared":
            images = _files(self.root / "images", IMAGE_EXTS)
            masks = _files(self.root / "masks", MASK_EXTS)
            disp_dir = self.root / "disparity"
            disps = _files(disp_dir, MASK_EXTS) if disp_dir.is_dir() else {}
            depth_dir = self.root / "depth"
            depths = _files(depth_dir, MASK_EXTS) if depth_dir.is_dir() else {}
            out = []
            for stem, img, mask in _pair(images, masks, str(self.root)):
                parts = stem.split("_")
                climate, traj, frame = (parts + ["", "", ""])[:3] if len(parts) >= 3 else ("", "", stem)
                seq = f"{climate}_{traj}" if traj else None
                out.append(Sample(img, mask, depth_path=depths.get(stem), disparity_path=disps.get(stem),
                                  sequence=seq, frame=frame, dataset=self.name, hfov_deg=self.HFOV_DEG,
                                  pitch_deg=self.PITCH_DEG))
            return out
        out = []
        for color_dir in sorted(self.root.glob("**/color_left/trajectory_*")):
            if not color_dir.is_dir():
                continue
            env = color_dir.parent.parent
            climate = env.name
            traj = color_dir.name.split("_")[-1]
            seg_dir = env / "segmentation" / color_dir.name
            if not seg_dir.is_dir():
                continue
            images = _files(color_dir, IMAGE_EXTS)
            masks = _files(seg_dir, MASK_EXTS)
            depth = _files(env / "depth" / color_dir.name, MASK_EXTS) if (env / "depth" / color_dir.name).is_dir() else {}
            disp_dir = env / "stereo_disparity" / color_dir.name
            disp = _files(disp_dir, MASK_EXTS) if disp_dir.is_dir() else {}
            for stem in sorted(set(images) & set(masks)):
                out.append(Sample(images[stem], masks[stem], depth_path=depth.get(stem), disparity_path=disp.get(stem),
                                  sequence=f"{climate}_{traj}", frame=stem, dataset=self.name,
                                  hfov_deg=self.HFOV_DEG, pitch_deg=self.PITCH_DEG))
        return out

    def group_of(self, sample: Sample) -> str:
        if not sample.sequence:
            return sample.id
        climate, _, traj = sample.sequence.partition("_")
        return _midair_flight_group(climate, traj)



# ---------------------------------------------------------------------------------------------------
class UAVidReader(Reader):
    """UAVid: `seqN/Images/*.png + seqN/Labels/*.png` (RGB palette), inside `uavid_train/`, `uavid_val/`
    (and the unlabelled `uavid_test/`) or directly under the root."""

    name = "uavid"
    default_label_map = "uavid"
    LAYOUTS = {"official": "[uavid_train|uavid_val/]seqN/Images/*.png + seqN/Labels/*.png"}

    def _seq_dirs(self) -> list[Path]:
        dirs = [p for p in sorted(self.root.glob("seq*")) if (p / "Images").is_dir()]
        dirs += [p for p in sorted(self.root.glob("*/seq*")) if (p / "Images").is_dir()]
        return dirs

    def _detect(self):
        return "official" if self._seq_dirs() else None

    def _list(self):
        out = []
        for seq_dir in self._seq_dirs():
            lab = seq_dir / "Labels"
            if not lab.is_dir():
                continue  # uavid_test has no labels
            split_dir = seq_dir.parent.name if seq_dir.parent != self.root else ""
            seq = f"{split_dir}-{seq_dir.name}" if split_dir else seq_dir.name
            for stem, img, mask in _pair(_files(seq_dir / "Images", IMAGE_EXTS), _files(lab, MASK_EXTS), str(seq_dir)):
                out.append(Sample(img, mask, sequence=seq, frame=stem, dataset=self.name))
        return out

    def official_split(self, sample):
        parent = sample.image_path.parent.parent.parent.name
        return {"uavid_train": "train", "uavid_val": "val"}.get(parent)


# ---------------------------------------------------------------------------------------------------
_IMG_DIR_NAMES = ("images", "image", "img", "imgs", "rgb", "color", "jpegimages")
_MASK_DIR_NAMES = ("labels", "label", "masks", "mask", "semantic", "segmentation", "seg", "gt", "annotations")


def _find_pairs(root: Path, max_depth: int = 4) -> list[tuple[Path, Path]]:
    """(image folder, mask folder) siblings anywhere below root, named as in _IMG/_MASK_DIR_NAMES."""
    pairs = []
    for dirpath, dirnames, _ in os.walk(root):
        depth = len(Path(dirpath).relative_to(root).parts)
        if depth > max_depth:
            dirnames[:] = []
            continue
        lower = {d.lower(): d for d in dirnames}
        img = next((lower[n] for n in _IMG_DIR_NAMES if n in lower), None)
        mask = next((lower[n] for n in _MASK_DIR_NAMES if n in lower), None)
        if img and mask:
            pairs.append((Path(dirpath) / img, Path(dirpath) / mask))
    return pairs


class VALIDReader(Reader):
    """VALID (virtual aerial images, 6 environments x altitudes).

    The official archive layout could not be checked offline, so this reader accepts any tree whose
    leaf folders hold an image folder and a label folder side by side (images|img|rgb + labels|label|
    semantic|segmentation|masks); the path above them (environment/altitude) becomes the sequence id.
    """

    name = "valid"
    default_label_map = "valid"
    LAYOUTS = {"tree": "<environment>/<altitude>/{images|img|rgb}/ + {labels|semantic|segmentation|masks}/"}

    def _detect(self):
        self._pairs = _find_pairs(self.root)
        return "tree" if self._pairs else None

    def _list(self):
        out = []
        for img_dir, mask_dir in self._pairs:
            rel = img_dir.parent.relative_to(self.root)
            seq = "-".join(rel.parts) or None
            for stem, img, mask in _pair(_files(img_dir, IMAGE_EXTS), _files(mask_dir, MASK_EXTS), str(img_dir.parent)):
                out.append(Sample(img, mask, sequence=seq, frame=stem, dataset=self.name))
        return out


# ---------------------------------------------------------------------------------------------------
class FolderReader(Reader):
    """Any dataset as an images folder + a masks folder paired by file name, with a user label map.

    Args:
        root: dataset folder.
        images, masks: sub-folder names (default "images" and "masks").
        depth: optional sub-folder of metric depth maps (float16-bit PNG, .npy or .exr-free float TIFF).
        label_map: the label map (name or file) to use with these masks.
        sequence_regex: regex with one group that extracts the sequence id from the file stem; default:
            the part before the last '_' (e.g. '041007' of '041007_003'); no '_' -> no sequence.
    """

    name = "folder"
    default_label_map = None
    LAYOUTS = {"folder": "<root>/images/* + <root>/masks/* with matching file names"}

    def __init__(self, root, images: str = "images", masks: str = "masks", depth: str | None = None,
                 label_map: str | None = None, sequence_regex: str | None = None) -> None:
        self._images, self._masks, self._depth = images, masks, depth
        try:
            self._regex = re.compile(sequence_regex) if sequence_regex else None
        except re.error as exc:
            raise SafelandError(f"sequence_regex {sequence_regex!r} is not a valid regular expression ({exc})") from None
        super().__init__(root, label_map=label_map)

    def _detect(self):
        return "folder" if (self.root / self._images).is_dir() and (self.root / self._masks).is_dir() else None

    def _list(self):
        depths = {}
        if self._depth:
            ddir = self.root / self._depth
            if not ddir.is_dir():
                raise SafelandError(f"depth folder {ddir}: no such folder")
            depths = _files(ddir, (".png", ".npy", ".tif", ".tiff"))
        out = []
        pairs = _pair(_files(self.root / self._images, IMAGE_EXTS), _files(self.root / self._masks, MASK_EXTS),
                      str(self.root))
        for stem, img, mask in pairs:
            if self._regex is not None:
                m = self._regex.search(stem)
                seq = m.group(1) if m and m.groups() else (m.group(0) if m else None)
                frame = stem
            else:
                seq, _, frame = stem.rpartition("_")
                seq = seq or None
                frame = frame if seq else stem
            out.append(Sample(img, mask, depth_path=depths.get(stem), sequence=seq, frame=frame, dataset=self.name))
        return out


# name -> reader class; `create_reader` instantiates it.
READERS: dict[str, Callable[..., Reader]] = {
    "aeroscapes": AeroScapesReader,
    "semantic_drone": SemanticDroneReader,
    "icg": SemanticDroneReader,
    "midair": MidAirReader,
    "uavid": UAVidReader,
    "valid": VALIDReader,
    "folder": FolderReader,
}


def create_reader(name: str, root: str | os.PathLike, **options) -> Reader:
    """Reader `name` (see READERS, or "auto" to detect the dataset from the folder layout) on `root`.

    `options` are the reader's own keywords (`label_map`; the folder reader's `images`, `masks`, ...), checked
    against its signature.
    """
    if name == "auto":
        return detect_reader(root, **options)
    if name not in READERS:
        raise SafelandError(f"unknown dataset '{name}'; use one of {', '.join(sorted(READERS))} or 'auto'")
    from safeland.registry import create_from

    return create_from(READERS, name, "dataset reader", root=root, **options)


def detect_reader(root: str | os.PathLike, label_map: str | None = None) -> Reader:
    """The first dataset reader (other than the generic folder reader) that recognises `root`."""
    root = Path(root)
    if not root.is_dir():
        raise SafelandError(f"root {root}: no such folder")
    # Order matters: the specific layouts first; VALID's generic tree search last.
    for cls in (AeroScapesReader, SemanticDroneReader, MidAirReader, UAVidReader, VALIDReader):
        try:
            return cls(root, label_map=label_map)
        except SafelandError:
            continue
    expected = "; ".join(f"{cls.name} ({' | '.join(cls.LAYOUTS.values())})"
                         for cls in (AeroScapesReader, SemanticDroneReader, MidAirReader, UAVidReader, VALIDReader))
    raise SafelandError(f"root {root}: no known dataset layout found; expected one of: {expected}")
