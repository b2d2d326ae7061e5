"""Procedural, seeded static worlds: a textured ground plane plus simple solids standing on it.

World frame: ENU metres, X east, Y north, Z up, ground at Z = 0 (see `safeland.types`). A world covers
`[-half_extent_m, half_extent_m]^2`; beyond it the ground rasters are mirrored so far-looking cameras
still see ground.

The ground is a set of rasters at `gsd_m` metres per cell: class ids (road, path, grass, pavement,
water), albedo (uint8 RGB with procedural noise, road markings and paving joints) and a detail-noise
field that also textures the solids. Solids are convex polyhedra (buildings with gable, hip or flat
roofs; cars as body + cabin boxes) and ellipsoids (tree crowns, people). Together they form a height
field: `height_at` gives its value, and the renderer ray-casts exactly these shapes, so depth, normals,
labels and heights agree by construction.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.io import PACKAGE_DIR

LABEL_MAP_PATH = PACKAGE_DIR / "labels" / "maps" / "sim.json"

# Class ids: must match safeland/labels/maps/sim.json (checked by the tests).
SKY, ROAD, PATH, GRASS, PAVEMENT, WATER, TREE, ROOF, WALL, CAR, PERSON = range(11)


@functools.lru_cache(maxsize=1)
def sim_label_map() -> dict:
    """The simulator's label map as parsed JSON: {"name", "classes": [{name, id, color, rank, grade}], ...}."""
    return json.loads(LABEL_MAP_PATH.read_text(encoding="utf-8"))


@functools.lru_cache(maxsize=2)
def _lut(key: str) -> np.ndarray:
    lut = np.full(256, 255, np.uint8)
    for c in sim_label_map()["classes"]:
        lut[c["id"]] = c[key]
    return lut


def ranks_from_ids(class_ids: np.ndarray) -> np.ndarray:
    """uint8 (H, W) safety ranks 0..4 from sim class ids via sim.json (255 for ids it does not define)."""
    return _lut("rank")[np.asarray(class_ids, dtype=np.uint8)]


def class_colors() -> np.ndarray:
    """uint8 (256, 3) colour per class id (black for undefined ids), for label visualisations."""
    pal = np.zeros((256, 3), np.uint8)
    for c in sim_label_map()["classes"]:
        pal[c["id"]] = c["color"]
    return pal


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class Solid:
    """One object: a convex polyhedron (planes) or an ellipsoid (center + radii).

    Attributes:
        kind: "building", "tree", "car" or "person".
        instance_id: > 0, unique in the world (agents keep theirs across frames).
        color: float32 (3,) base albedo in 0..255.
        planes: float64 (P, 4) rows (nx, ny, nz, o) with unit outward normals; inside iff n . X <= o.
        plane_class: uint8 (P,) class id of each face (roof vs wall).
        center, radii: float64 (3,) ellipsoid centre and semi-axes (when planes is None).
        class_id: class of an ellipsoid.
        aabb: float64 (2, 3) world bounding box (min, max).
        corners: float64 (8, 3) oriented bounding box, corner k at (+-u, +-w, z0|z1) by bits 0, 1, 2 of k
            (tighter than the AABB for rotated boxes; None = use the AABB).
    """

    kind: str
    instance_id: int
    color: np.ndarray
    aabb: np.ndarray
    planes: np.ndarray | None = None
    plane_class: np.ndarray | None = None
    center: np.ndarray | None = None
    radii: np.ndarray | None = None
    class_id: int = 0
    info: dict = field(default_factory=dict)
    corners: np.ndarray | None = None


def box_planes(cx: float, cy: float, heading_rad: float, half_len_m: float, half_wid_m: float,
               z0_m: float, z1_m: float) -> np.ndarray:
    """(6, 4) outward planes of an upright box: +-forward, +-side, top, bottom."""
    f = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    s = np.array([-math.sin(heading_rad), math.cos(heading_rad), 0.0])
    c = np.array([cx, cy, 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    rows = [(f, f @ c + half_len_m), (-f, -f @ c + half_len_m), (s, s @ c + half_wid_m),
            (-s, -s @ c + half_wid_m), (ez, z1_m), (-ez, -z0_m)]
    return np.array([[*n, o] for n, o in rows], dtype=np.float64)


def _obb_corners(cx, cy, heading, hl, hw, z0, z1) -> np.ndarray:
    u = np.array([math.cos(heading), math.sin(heading), 0.0]) * hl
    w = np.array([-math.sin(heading), math.cos(heading), 0.0]) * hw
    c = np.array([cx, cy, 0.0])
    return np.array([c + (1 if k & 1 else -1) * u + (1 if k & 2 else -1) * w + [0, 0, z1 if k & 4 else z0]
                     for k in range(8)])


def _aabb_of_box(cx, cy, heading, hl, hw, z0, z1) -> np.ndarray:
    ext_x = abs(math.cos(heading)) * hl + abs(math.sin(heading)) * hw
    ext_y = abs(math.sin(heading)) * hl + abs(math.cos(heading)) * hw
    return np.array([[cx - ext_x, cy - ext_y, z0], [cx + ext_x, cy + ext_y, z1]])


def make_building(instance_id: int, cx: float, cy: float, yaw_rad: float, half_len_m: float, half_wid_m: float,
                  eave_m: float, ridge_m: float, roof: str, color: np.ndarray) -> Solid:
    """A building: box walls up to the eaves, then a gable (ridge along the long axis), hip or flat roof."""
    u = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    w = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    c = np.array([cx, cy, 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    rows = [(u, u @ c + half_len_m, WALL), (-u, -u @ c + half_len_m, WALL), (w, w @ c + half_wid_m, WALL),
            (-w, -w @ c + half_wid_m, WALL), (-ez, 0.0, WALL)]
    if roof == "flat":
        rows.append((ez, eave_m, ROOF))
        top = eave_m
    else:
        slope = (ridge_m - eave_m) / half_wid_m  # the same pitch on every roof face
        for sgn in (1.0, -1.0):
            n = sgn * slope * w + ez
            rows.append((n, sgn * slope * (w @ c) + ridge_m, ROOF))
        if roof == "hip":
            for sgn in (1.0, -1.0):
                n = sgn * slope * u + ez
                rows.append((n, sgn * slope * (u @ c) + slope * half_len_m + eave_m, ROOF))
        top = ridge_m
    planes, classes = [], []
    for n, o, k in rows:
        norm = float(np.linalg.norm(n))
        planes.append([*(n / norm), o / norm])
        classes.append(k)
    return Solid("building", instance_id, np.asarray(color, np.float32),
                 _aabb_of_box(cx, cy, yaw_rad, half_len_m, half_wid_m, 0.0, top),
                 planes=np.array(planes), plane_class=np.array(classes, np.uint8),
                 info={"center_m": [cx, cy], "yaw_deg": math.degrees(yaw_rad), "size_m": [2 * half_len_m, 2 * half_wid_m],
                       "eave_m": eave_m, "ridge_m": top, "roof": roof},
                 corners=_obb_corners(cx, cy, yaw_rad, half_len_m, half_wid_m, 0.0, top))


def make_car(instance_id: int, x: float, y: float, heading_rad: float, color: np.ndarray) -> list[Solid]:
    """A car 4.4 x 1.8 m: a 0.9 m body box and a 0.6 m cabin on top (two solids, one instance id)."""
    body = box_planes(x, y, heading_rad, 2.2, 0.9, 0.0, 0.9)
    cx, cy = x - 0.2 * math.cos(heading_rad), y - 0.2 * math.sin(heading_rad)
    cabin = box_planes(cx, cy, heading_rad, 1.2, 0.8, 0.9, 1.5)
    info = {"center_m": [x, y], "heading_deg": math.degrees(heading_rad)}
    return [Solid("car", instance_id, np.asarray(color, np.float32), _aabb_of_box(x, y, heading_rad, 2.2, 0.9, 0, 0.9),
                  planes=body, plane_class=np.full(6, CAR, np.uint8), info=info,
                  corners=_obb_corners(x, y, heading_rad, 2.2, 0.9, 0.0, 0.9)),
            Solid("car", instance_id, np.asarray(color, np.float32) * 0.55,
                  _aabb_of_box(cx, cy, heading_rad, 1.2, 0.8, 0.9, 1.5),
                  planes=cabin, plane_class=np.full(6, CAR, np.uint8), info=info,
                  corners=_obb_corners(cx, cy, heading_rad, 1.2, 0.8, 0.9, 1.5))]


def make_person(instance_id: int, x: float, y: float, color: np.ndarray, height_m: float = 1.75) -> Solid:
    """A person: an upright ellipsoid 0.5 x 0.5 x height_m standing on the ground."""
    r = np.array([0.25, 0.25, height_m / 2.0])
    c = np.array([x, y, height_m / 2.0])
    return Solid("person", instance_id, np.asarray(color, np.float32), np.stack([c - r, c + r]), center=c, radii=r,
                 class_id=PERSON, info={"center_m": [x, y], "height_m": height_m})


def make_tree(instance_id: int, x: float, y: float, crown_radius_m: float, crown_center_m: float,
              color: np.ndarray) -> Solid:
    """A tree crown: an ellipsoid (slightly flattened sphere) whose trunk it hides from above."""
    r = np.array([crown_radius_m, crown_radius_m, 0.85 * crown_radius_m])
    c = np.array([x, y, crown_center_m])
    return Solid("tree", instance_id, np.asarray(color, np.float32), np.stack([c - r, c + r]), center=c, radii=r,
                 class_id=TREE, info={"center_m": [x, y], "crown_radius_m": crown_radius_m,
                                      "top_m": crown_center_m + r[2]})


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class Lane:
    """A straight line agents move along: point p0_m + s * direction, s in [0, length_m]."""

    kind: str  # "road" (cars) or "walk" (people)
    p0_m: np.ndarray
    direction: np.ndarray
    length_m: float

    def point(self, s_m: float) -> np.ndarray:
        return self.p0_m + self.direction * s_m


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class Scene:
    """A static world.

    Attributes:
        seed: generator seed.
        half_extent_m: the world covers [-half_extent_m, half_extent_m]^2 metres.
        gsd_m: metres per raster cell.
        ground_class: uint8 (N, N) class ids; row i covers y = -half + (i + 0.5) res (north up the rows).
        ground_albedo: uint8 (N, N, 3) RGB.
        detail: float32 (N, N) noise in about [-1, 1], texture for solids.
        solids: static objects.
        lanes: lines agents may move along (road lanes, footpaths, sidewalks).
        sun: float64 (3,) unit vector towards the sun (world frame).
        shadow: uint8 (N, N), 255 where static solids shadow the ground (already applied to the albedo).
    """

    seed: int
    half_extent_m: float
    gsd_m: float
    ground_class: np.ndarray
    ground_albedo: np.ndarray
    detail: np.ndarray
    solids: list[Solid]
    lanes: list[Lane]
    sun: np.ndarray
    shadow: np.ndarray | None = None

    def cell_of(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """Continuous raster (col, row) of world points (cell centres at integers)."""
        return ((np.asarray(x_m) + self.half_extent_m) / self.gsd_m - 0.5,
                (np.asarray(y_m) + self.half_extent_m) / self.gsd_m - 0.5)

    def height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Top-surface height (m) of the static world at world points: the world's height field.

        Args:
            x_m, y_m: float arrays of the same shape, world metres.

        Returns:
            float64 array of that shape, 0 on bare ground.
        """
        x = np.asarray(x_m, np.float64)
        y = np.asarray(y_m, np.float64)
        xy = np.stack([x.ravel(), y.ravel()], -1)
        top = np.zeros(xy.shape[0])
        for s in self.solids:
            idx = np.flatnonzero((xy[:, 0] >= s.aabb[0, 0]) & (xy[:, 0] <= s.aabb[1, 0])
                                 & (xy[:, 1] >= s.aabb[0, 1]) & (xy[:, 1] <= s.aabb[1, 1]))
            if idx.size == 0:
                continue
            p = xy[idx]
            if s.planes is not None:
                n, off = s.planes[:, :3], s.planes[:, 3]
                lateral = np.abs(n[:, 2]) < 1e-12  # walls: bound the footprint
                upper = n[:, 2] > 1e-12  # roof / top faces: bound the height from above
                inside = np.all(p @ n[lateral, :2].T <= off[lateral] + 1e-9, axis=1)
                z_top = np.min((off[upper] - p @ n[upper, :2].T) / n[upper, 2], axis=1)
                h = np.where(inside, z_top, 0.0)
            else:
                rel = (p - s.center[:2]) / s.radii[:2]
                q = 1.0 - np.sum(rel * rel, axis=1)
                h = np.where(q >= 0, s.center[2] + s.radii[2] * np.sqrt(np.clip(q, 0, None)), 0.0)
            top[idx] = np.maximum(top[idx], h)
        return top.reshape(x.shape)


def _fractal_noise(rng: np.random.Generator, n: int, cells: tuple[int, ...], weights: tuple[float, ...]) -> np.ndarray:
    """float32 (n, n) smooth noise, ~zero mean, ~unit std: bicubic-upsampled random grids summed."""
    out = np.zeros((n, n), np.float32)
    for c, w in zip(cells, weights):
        g = rng.standard_normal((c + 3, c + 3), dtype=np.float32)
        up = cv2.resize(g, (n + 3 * n // c, n + 3 * n // c), interpolation=cv2.INTER_CUBIC)
        cv2.scaleAdd(up[:n, :n], float(w), out, dst=out)
    out *= np.float32(1.0 / max(float(out[::7, ::7].std()), 1e-6))  # a subsample gives the std to ~1%
    return out


_GROUND_RGB = {GRASS: (72, 128, 48), ROAD: (78, 78, 84), PATH: (170, 146, 108), PAVEMENT: (172, 168, 160),
               WATER: (38, 74, 112)}
_GROUND_NOISE = {GRASS: 0.22, ROAD: 0.07, PATH: 0.13, PAVEMENT: 0.06, WATER: 0.04}
_ROOF_RGB = [(150, 62, 44), (120, 50, 40), (96, 96, 104), (70, 72, 80), (160, 100, 60), (128, 128, 120)]
_WALL_RGB = [(200, 190, 170), (180, 160, 140), (210, 205, 200), (150, 140, 130)]
_CAR_RGB = [(200, 30, 30), (230, 230, 230), (30, 30, 35), (40, 70, 160), (150, 150, 155), (200, 180, 40)]
_SHIRT_RGB = [(220, 40, 40), (40, 90, 200), (240, 240, 240), (250, 200, 30), (30, 150, 60), (160, 60, 170)]


def _to_px(scene_half: float, res: float, pts_m: np.ndarray) -> np.ndarray:
    """World (x, y) metres -> raster (col, row) integer points for cv2 drawing, with 4 fractional bits."""
    p = (np.asarray(pts_m, np.float64) + scene_half) / res - 0.5
    return np.round(p * 16).astype(np.int32)


def generate_scene(seed: int = 0, half_extent_m: float = 80.0, gsd_m: float = 0.1) -> Scene:
    """Build a seeded world: roads with sidewalks, footpaths, a plaza, ponds, buildings, trees, parked
    cars and standing people. The same seed always gives the same world (bit for bit)."""
    return _generate_scene_cached(int(seed), float(half_extent_m), float(gsd_m))


@functools.lru_cache(maxsize=4)
def _generate_scene_cached(seed: int, half: float, res: float) -> Scene:
    # The order of the random draws below defines each seed's world: helpers are called in a fixed order.
    grid = _Grid(half, res, _world_cells(half, res))
    rng = np.random.default_rng(seed)
    cls, lanes, road_lines = _lay_ground(rng, grid)
    ground_albedo, detail = _ground_albedo(rng, grid, cls, road_lines)
    # Solids. `free` marks cells where nothing else may stand (roads, sidewalks, water, paths, solids).
    free = _Occupancy(grid, (cls != GRASS).astype(np.uint8))
    solids: list[Solid] = []
    _place_buildings(rng, grid, free, road_lines, solids)
    _place_trees(rng, grid, free, solids)
    _place_parked_cars(rng, grid, road_lines, solids)
    _place_people(rng, grid, free, cls, solids)
    az, el = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(35, 65))
    sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    ground_albedo, shadow = _bake_shadows(grid, solids, sun, ground_albedo)
    detail = detail.astype(np.float32)
    for arr in (cls, ground_albedo, detail, shadow):
        arr.flags.writeable = False  # worlds are cached and shared by every frame: keep them immutable
    return Scene(seed, half, res, cls, ground_albedo, detail, solids, lanes, sun, shadow)


def _world_cells(half: float, res: float) -> int:
    """Cells per side of a world of this size and resolution, after checking both."""
    if not (10.0 <= half <= 1000.0):
        raise SafelandError(f"half_extent_m must be between 10 and 1000 metres, got {half}")
    if not (0.02 <= res <= 1.0):
        raise SafelandError(f"gsd_m must be between 0.02 and 1 metres per cell, got {res}")
    n = int(round(2 * half / res))
    if n > 8000:
        raise SafelandError(f"a {2 * half} m world at {res} m per cell needs {n}x{n} cells; raise gsd_m")
    return n


@dataclass(frozen=True)
class _Grid:
    """The ground raster being built: half extent (m), metres per cell, cells per side."""

    half: float
    res: float
    n: int
    shift: int = 4  # cv2 fractional bits used by px()

    def px(self, pts_m: np.ndarray) -> np.ndarray:
        return _to_px(self.half, self.res, pts_m)

    def thick(self, w_m: float) -> int:
        """A line width in cells."""
        return max(1, int(round(w_m / self.res)))


class _Occupancy:
    """Cells where nothing more may stand, and the test whether a new footprint fits."""

    def __init__(self, grid: _Grid, blocked: np.ndarray):
        self.grid, self.blocked = grid, blocked

    def footprint_free(self, poly_m: np.ndarray, margin_m: float) -> bool:
        # Rasterise into a small crop around the polygon: a full-size mask per attempt costs seconds.
        g = self.grid
        pts = g.px(poly_m)
        k = int(math.ceil(margin_m / g.res))
        lo = pts.min(0) // 16 - k - 1
        hi = pts.max(0) // 16 + k + 2
        if (lo < 0).any() or (hi > g.n).any():
            return False
        m = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillPoly(m, [pts - lo * 16], 1, cv2.LINE_8, g.shift)
        if k > 0:
            m = cv2.dilate(m, np.ones((2 * k + 1, 2 * k + 1), np.uint8))
        return not bool((self.blocked[lo[1]:hi[1], lo[0]:hi[0]] & m).any())

    def mark(self, poly_m: np.ndarray) -> None:
        cv2.fillPoly(self.blocked, [self.grid.px(poly_m)], 1, cv2.LINE_8, self.grid.shift)


def _lay_ground(rng: np.random.Generator, g: _Grid):
    """Ground classes (uint8 (n, n)), the lanes agents follow, and the roads as (p0, p1, d, nrm, off)."""
    half, res, px, shift = g.half, g.res, g.px, g.shift
    cls = np.full((g.n, g.n), GRASS, np.uint8)
    lanes: list[Lane] = []
    # Ponds: filled ellipses, drawn first so that roads and footpaths (bridges) cross over them.
    for _ in range(int(rng.integers(1, 3))):
        c = rng.uniform(-0.8 * half, 0.8 * half, 2)
        ax = rng.uniform(6, 18, 2)
        cv2.ellipse(cls, tuple(int(v) for v in px(c) // 16), (int(ax[0] / res), int(ax[1] / res)),
                    float(rng.uniform(0, 180)), 0, 360, WATER, -1)

    # Footpaths: straight 2 m dirt paths.
    for _ in range(int(rng.integers(2, 5))):
        th = rng.uniform(0, math.pi)
        d = np.array([math.cos(th), math.sin(th)])
        nrm = np.array([-d[1], d[0]])
        off = rng.uniform(-0.5 * half, 0.5 * half)
        p0, p1 = off * nrm - 1.5 * half * d, off * nrm + 1.5 * half * d
        cv2.line(cls, tuple(px(p0)), tuple(px(p1)), PATH, g.thick(2.0), cv2.LINE_8, shift)
        lanes.append(Lane("walk", p0, d, 3.0 * half))

    # A paved plaza.
    c = rng.uniform(-0.5 * half, 0.5 * half, 2)
    rect = ((float(px(c)[0] / 16), float(px(c)[1] / 16)), (rng.uniform(15, 30) / res, rng.uniform(12, 25) / res),
            float(rng.uniform(0, 180)))
    cv2.fillPoly(cls, [np.round(cv2.boxPoints(rect)).astype(np.int32)], PAVEMENT)

    # Roads: straight, 8 m wide, with 2.5 m sidewalks; the first one passes near the origin so the default
    # view shows a road.
    road_lines = []
    for k in range(int(rng.integers(2, 4))):
        th = rng.uniform(0, math.pi)
        d = np.array([math.cos(th), math.sin(th)])
        nrm = np.array([-d[1], d[0]])
        off = rng.uniform(-12, 12) if k == 0 else rng.uniform(-0.7 * half, 0.7 * half)
        p0, p1 = off * nrm - 1.5 * half * d, off * nrm + 1.5 * half * d
        cv2.line(cls, tuple(px(p0)), tuple(px(p1)), PAVEMENT, g.thick(13.0), cv2.LINE_8, shift)
        road_lines.append((p0, p1, d, nrm, off))
    for p0, p1, d, nrm, off in road_lines:
        cv2.line(cls, tuple(px(p0)), tuple(px(p1)), ROAD, g.thick(8.0), cv2.LINE_8, shift)
        # Lane centres 1 m from the axis (parked cars stand at 3 m), driving on the right (nrm points
        # left of d), and the two sidewalks.
        lanes.append(Lane("road", p0 - 1.0 * nrm, d, 3.0 * half))
        lanes.append(Lane("road", p1 + 1.0 * nrm, -d, 3.0 * half))
        for side in (-1.0, 1.0):
            lanes.append(Lane("walk", p0 + side * 5.25 * nrm, d, 3.0 * half))
    return cls, lanes, road_lines


def _ground_albedo(rng: np.random.Generator, g: _Grid, cls: np.ndarray, road_lines) -> tuple[np.ndarray, np.ndarray]:
    """Albedo: per-class colour modulated by class-specific noise, then markings and paving joints; and the
    detail-noise field (float, (n, n)) that textures the solids."""
    n, res, half, px = g.n, g.res, g.half, g.px
    base = np.zeros((256, 3), np.float32)
    amp = np.zeros(256, np.float32)
    for k, rgb in _GROUND_RGB.items():
        base[k] = rgb
        amp[k] = _GROUND_NOISE[k]
    coarse = _fractal_noise(rng, n, (8, 32), (1.0, 0.5))
    fine = _fractal_noise(rng, n, (256, 1024), (0.6, 1.0))
    grain = rng.standard_normal((n, n), dtype=np.float32)
    # Per-plane arithmetic with lookup tables: boolean fancy indexing over (N, N, 3) costs seconds here.
    mod = 1.0 + cv2.LUT(cls, amp) * (0.8 * coarse + 0.9 * fine + 0.5 * grain)
    tile = max(2, int(round(0.6 / res)))  # 0.6 m paving slabs with darker joints
    on_joint = (np.arange(n) % tile) == 0
    mod *= np.where((on_joint[:, None] | on_joint[None, :]) & (cls == PAVEMENT), np.float32(0.8), np.float32(1.0))
    marks = np.zeros((n, n), np.uint8)
    for p0, p1, d, nrm, off in road_lines:
        for s in np.arange(0.0, 3.0 * half, 6.0):  # dashed centre line: 3 m dash every 6 m
            cv2.line(marks, tuple(px(p0 + s * d)), tuple(px(p0 + (s + 3.0) * d)), 1, g.thick(0.15), cv2.LINE_8,
                     g.shift)
    painted = (marks > 0) & (cls == ROAD)
    planes = []
    for ch, paint in enumerate((225.0, 225.0, 215.0)):
        plane = cv2.LUT(cls, np.ascontiguousarray(base[:, ch])) * mod
        if ch == 0:
            plane *= np.where(cls == GRASS, 1.0 + 0.25 * coarse, np.float32(1.0))  # patches of drier grass
        planes.append(np.where(painted, np.float32(paint), plane))
    ground_albedo = cv2.merge([cv2.convertScaleAbs(p_) for p_ in planes])  # saturating cast to uint8
    detail = _fractal_noise(rng, n, (64, 512), (0.7, 1.0)) * 0.5
    return ground_albedo, detail


def _place_buildings(rng: np.random.Generator, g: _Grid, free: _Occupancy, road_lines, solids: list[Solid]) -> None:
    """Buildings aligned with the roads; the first attempts are near the origin so the default view has a
    roof to look at."""
    half = g.half
    attempts, n_build = 0, int(rng.integers(25, 45))
    placed = 0
    while placed < n_build and attempts < 400:
        attempts += 1
        near = placed == 0 and attempts <= 60
        c = rng.uniform(-18, 18, 2) if near else rng.uniform(-0.95 * half, 0.95 * half, 2)
        hl, hw = rng.uniform(4.0, 10.0), rng.uniform(3.5, 6.0)
        if hw > hl:
            hl, hw = hw, hl
        # Align with the nearest road so the streets look planned.
        dists = [abs(float(c @ nrm) - off) for _, _, _, nrm, off in road_lines]
        d = road_lines[int(np.argmin(dists))][2]
        yaw = math.atan2(d[1], d[0]) + (math.pi / 2 if rng.random() < 0.3 else 0.0)
        u, w = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
        poly = np.array([c + su * hl * u + sw * hw * w for su, sw in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        if not free.footprint_free(poly, 1.5):
            continue
        eave = float(rng.uniform(3.0, 12.0))
        roof = str(rng.choice(["gable", "gable", "hip", "flat"]))
        ridge = eave + (hw * math.tan(math.radians(rng.uniform(20, 40))) if roof != "flat" else 0.0)
        roof_rgb = np.array(_ROOF_RGB[int(rng.integers(len(_ROOF_RGB)))], np.float32)
        solid = make_building(_next_id(solids), float(c[0]), float(c[1]), yaw, hl, hw, eave, ridge, roof, roof_rgb)
        solid.info["wall_rgb"] = list(_WALL_RGB[int(rng.integers(len(_WALL_RGB)))])
        solids.append(solid)
        free.mark(poly)
        placed += 1


def _next_id(solids: list[Solid]) -> int:
    """Instance id of the next object: one more than the last (a car's two boxes share one id)."""
    return solids[-1].instance_id + 1 if solids else 1


def _place_trees(rng: np.random.Generator, g: _Grid, free: _Occupancy, solids: list[Solid]) -> None:
    """Trees on free grass."""
    for _ in range(int(rng.integers(120, 220))):
        c = rng.uniform(-0.98 * g.half, 0.98 * g.half, 2)
        r = float(rng.uniform(1.5, 3.5))
        circle = np.array([c + r * np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, 2 * math.pi, 12, False)])
        if not free.footprint_free(circle, 0.0):
            continue
        rgb = np.array([rng.uniform(30, 60), rng.uniform(70, 110), rng.uniform(25, 45)], np.float32)
        solids.append(make_tree(_next_id(solids), float(c[0]), float(c[1]), r, float(rng.uniform(2.0, 5.0)) + r, rgb))
        free.mark(circle * 0.6 + c * 0.4)  # crowns may touch, trunks not


def _place_parked_cars(rng: np.random.Generator, g: _Grid, road_lines, solids: list[Solid]) -> None:
    """Parked cars along the kerb (static scenery)."""
    for p0, p1, d, nrm, off in road_lines:
        for _ in range(int(rng.integers(4, 10))):
            s = rng.uniform(0.2, 0.8) * 3.0 * g.half
            side = rng.choice([-1.0, 1.0])
            pos = p0 + s * d + side * 3.0 * nrm
            if np.any(np.abs(pos) > 0.97 * g.half):
                continue
            heading = math.atan2(d[1], d[0]) + (0.0 if side < 0 else math.pi)
            rgb = np.array(_CAR_RGB[int(rng.integers(len(_CAR_RGB)))], np.float32)
            solids.extend(make_car(_next_id(solids), float(pos[0]), float(pos[1]), heading, rgb))


def _place_people(rng: np.random.Generator, g: _Grid, free: _Occupancy, cls: np.ndarray,
                  solids: list[Solid]) -> None:
    """Standing people on pavement, paths and grass."""
    walkable = (free.blocked == 0) | np.isin(cls, [PAVEMENT, PATH])
    n = g.n
    for _ in range(int(rng.integers(15, 30))):
        c = rng.uniform(-0.95 * g.half, 0.95 * g.half, 2)
        col, row = (int(v) for v in (c + g.half) / g.res)
        if not walkable[min(row, n - 1), min(col, n - 1)]:
            continue
        rgb = np.array(_SHIRT_RGB[int(rng.integers(len(_SHIRT_RGB)))], np.float32)
        solids.append(make_person(_next_id(solids), float(c[0]), float(c[1]), rgb, float(rng.uniform(1.55, 1.9))))


def _bake_shadows(g: _Grid, solids: list[Solid], sun: np.ndarray,
                  ground_albedo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Static cast shadows on the ground, baked into the albedo (the sun never moves within a world):
    (shaded albedo, shadow mask uint8 0..255)."""
    shadow = np.zeros((g.n, g.n), np.uint8)
    for solid in solids:
        pts = surface_points(solid)
        ground_pts = pts[:, :2] - (pts[:, 2:3] / sun[2]) * sun[None, :2]  # along the sun ray down to Z = 0
        hull = cv2.convexHull(g.px(ground_pts))
        cv2.fillConvexPoly(shadow, hull, 255, cv2.LINE_AA, g.shift)
    # Ambient light still reaches shadowed ground; blur by ~0.2 m for a soft penumbra.
    dark = cv2.GaussianBlur(shadow, (5, 5), 0).astype(np.float32) * np.float32(SHADOW_DEPTH / 255.0)
    return cv2.convertScaleAbs(ground_albedo.astype(np.float32) * (1.0 - dark)[..., None]), shadow


SHADOW_DEPTH = 0.45  # fraction of the light a cast shadow removes from the ground


def surface_points(solid: Solid) -> np.ndarray:
    """(N, 3) points whose convex hull is the solid: polyhedron vertices, or a dense ellipsoid sampling."""
    if solid.planes is None:
        a, b = np.meshgrid(np.linspace(0, 2 * math.pi, 24, endpoint=False), np.linspace(-math.pi / 2, math.pi / 2, 12))
        unit = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], -1).reshape(-1, 3)
        return solid.center + unit * solid.radii
    # Vertices of a convex polyhedron: intersections of plane triples that satisfy every plane.
    n, off = solid.planes[:, :3], solid.planes[:, 3]
    verts = []
    k = len(n)
    for i in range(k):
        for j in range(i + 1, k):
            for m in range(j + 1, k):
                A = n[[i, j, m]]
                if abs(np.linalg.det(A)) < 1e-9:
                    continue
                p = np.linalg.solve(A, off[[i, j, m]])
                if np.all(n @ p <= off + 1e-6):
                    verts.append(p)
    return np.array(verts)
