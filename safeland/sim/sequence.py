"""Dynamic scenarios: a moving camera over a static world, with walking people and driving cars.

Ground truth per scenario: every agent's world trajectory (metres, ENU) and per-frame box in pixels,
each frame's camera pose, and the exact homographies of the ground plane Z = 0 between consecutive
frames and from each frame to the first. Pixel coordinates follow OpenCV's remap/warpPerspective
convention: the centre of pixel (col, row) is at (col, row), so `cv2.warpPerspective(img_t, H_t_to_next,
size)` lines frame t's ground up with frame t+1. Boxes are xyxy pixel *edges* of the visible pixels:
(min col - 0.5, min row - 0.5, max col + 0.5, max row + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from safeland.errors import SafelandError
from safeland.sim.render import SimFrame, make_camera, render_view
from safeland.sim.world import Scene, Solid, _CAR_RGB, _SHIRT_RGB, generate_scene, make_car, make_person
from safeland.types import Camera


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class AgentTrack:
    """One moving agent.

    Attributes:
        agent_id: its instance id in `SimFrame.instance_ids`.
        kind: "person" or "car".
        positions_m: float64 (T, 2) world (x, y) of its ground-contact centre at each frame.
        headings_deg: float64 (T,) direction of travel, counter-clockwise from east.
        speed_mps: constant ground speed.
        boxes_xyxy: float32 (T, 4) box of its visible pixels (pixel edges); NaN where not visible.
        visible_px: int64 (T,) number of visible pixels.
        foot_px: float64 (T, 2) its ground-contact centre projected into each frame (may lie outside).
    """

    agent_id: int
    kind: str
    positions_m: np.ndarray
    headings_deg: np.ndarray
    speed_mps: float
    boxes_xyxy: np.ndarray = field(default=None)  # type: ignore[assignment]
    visible_px: np.ndarray = field(default=None)  # type: ignore[assignment]
    foot_px: np.ndarray = field(default=None)  # type: ignore[assignment]

    def to_dict(self) -> dict:
        def rows(a, nd=4):
            return [[None if not np.isfinite(v) else round(float(v), nd) for v in r] for r in np.asarray(a)]
        return {"id": int(self.agent_id), "kind": self.kind, "speed_mps": round(float(self.speed_mps), 4),
                "positions_m": rows(self.positions_m), "headings_deg": [round(float(v), 4) for v in self.headings_deg],
                "boxes_xyxy": rows(self.boxes_xyxy, 2), "visible_px": [int(v) for v in self.visible_px],
                "foot_px": rows(self.foot_px, 3)}


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class Scenario:
    """A rendered sequence with exact ground truth.

    Attributes:
        seed: world and motion seed.
        fps: frames per second.
        frames: the rendered frames (each with its camera pose).
        agents: moving agents and their tracks.
        homographies_to_next: float64 (T-1, 3, 3): ground pixels of frame t -> frame t+1 (H[2, 2] = 1).
        homographies_to_first: float64 (T, 3, 3): ground pixels of frame t -> frame 0 (identity at t = 0).
    """

    seed: int
    fps: float
    frames: list[SimFrame]
    agents: list[AgentTrack]
    homographies_to_next: np.ndarray
    homographies_to_first: np.ndarray

    @property
    def world(self) -> Scene:
        return self.frames[0].world

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(len(self.frames)) / self.fps

    def to_dict(self) -> dict:
        """JSON-ready ground truth (no images)."""
        cam = self.frames[0].camera
        return {
            "seed": self.seed, "fps": self.fps, "n_frames": len(self.frames),
            "pixel_convention": "pixel (col, row) centre at (col, row); boxes are pixel edges",
            "camera": {"width_px": cam.width_px, "height_px": cam.height_px, "fx_px": cam.fx_px, "fy_px": cam.fy_px,
                       "cx_px": cam.cx_px, "cy_px": cam.cy_px, "pitch_deg": cam.pitch_deg},
            "poses": [{"t_s": round(float(i / self.fps), 6), "position_m": [round(float(v), 6) for v in f.position_m],
                       "yaw_deg": round(f.yaw_deg, 6)} for i, f in enumerate(self.frames)],
            "homographies_to_next": [h.tolist() for h in self.homographies_to_next],
            "homographies_to_first": [h.tolist() for h in self.homographies_to_first],
            "agents": [a.to_dict() for a in self.agents],
        }


def ground_homography(frame_a: SimFrame, frame_b: SimFrame) -> np.ndarray:
    """Exact 3x3 homography of the ground plane Z = 0 from frame_a's pixels to frame_b's (H[2, 2] = 1)."""
    H = frame_b.ground_to_image() @ np.linalg.inv(frame_a.ground_to_image())
    return H / H[2, 2]


def _agent_solids(kind: str, agent_id: int, pos: np.ndarray, heading_rad: float, color: np.ndarray,
                  height_m: float) -> list[Solid]:
    if kind == "car":
        return make_car(agent_id, float(pos[0]), float(pos[1]), heading_rad, color)
    return [make_person(agent_id, float(pos[0]), float(pos[1]), color, height_m)]


def simulate_sequence(seed: int = 0, n_frames: int = 16, fps: float = 10.0, size_px=(512, 512),
                      altitude_m: float = 30.0, pitch_deg: float = 0.0, hfov_deg: float = 60.0,
                      velocity_mps: Sequence[float] = (1.0, 2.0), yaw_rate_dps: float = 3.0,
                      climb_mps: float = -0.5, n_people: int = 8, n_cars: int = 4,
                      camera: Camera | None = None, progress: bool = False) -> Scenario:
    """Render a moving-camera sequence over the seeded world with moving agents.

    Agents: cars drive along road lanes (4-9 m/s), people walk along footpaths and sidewalks
    (0.9-1.6 m/s), all starting near the camera's ground track so most are in view. The static world is
    the one `render_scene(seed)` shows.

    Args:
        seed: world and motion seed.
        n_frames: number of frames (>= 1).
        fps: frame rate (> 0).
        size_px, altitude_m, pitch_deg, hfov_deg, camera: as for `render_scene` (altitude at frame 0).
        velocity_mps: camera ground velocity (east, north) in m/s.
        yaw_rate_dps: camera yaw rate, degrees per second counter-clockwise seen from above.
        climb_mps: vertical speed (negative = descending).
        n_people, n_cars: number of moving agents of each kind.
        progress: show a progress bar while rendering.

    Returns:
        Scenario.
    """
    if int(n_frames) < 1:
        raise SafelandError(f"n_frames must be at least 1, got {n_frames}")
    if not (math.isfinite(fps) and fps > 0):
        raise SafelandError(f"fps must be a positive number, got {fps}")
    if n_people < 0 or n_cars < 0:
        raise SafelandError(f"agent counts must be >= 0, got {n_people} people and {n_cars} cars")
    n_frames = int(n_frames)
    cam = make_camera(size_px, camera, altitude_m, pitch_deg, hfov_deg)
    duration = (n_frames - 1) / fps
    if cam.altitude_m + climb_mps * duration < 2.0:
        raise SafelandError(f"climb_mps {climb_mps} brings the camera below 2 m within {duration:.1f} s; "
                            "climb less or render fewer frames")
    scene = generate_scene(seed)
    rng = np.random.default_rng([seed, 7919])  # motion stream, independent of the world's
    vel = np.asarray(velocity_mps, np.float64).reshape(2)
    times = np.arange(n_frames) / fps
    mid = vel * duration / 2.0  # agents start around the middle of the camera's ground track

    tracks: list[AgentTrack] = []
    looks: list[tuple[np.ndarray, float]] = []
    next_id = max((s.instance_id for s in scene.solids), default=0) + 1
    road = [ln for ln in scene.lanes if ln.kind == "road"]
    walk = [ln for ln in scene.lanes if ln.kind == "walk"]
    for kind, count, lanes, (v_lo, v_hi), spread in (("car", n_cars, road, (4.0, 9.0), 15.0),
                                                     ("person", n_people, walk, (0.9, 1.6), 15.0)):
        if count and not lanes:
            raise SafelandError(f"world {seed} has no lanes for {kind}s")
        # Prefer lanes that pass near the camera track.
        dist = np.array([abs(float(ln.direction[0] * (mid - ln.p0_m)[1] - ln.direction[1] * (mid - ln.p0_m)[0]))
                         for ln in lanes])
        order = np.argsort(dist)
        for k in range(count):
            ln = lanes[int(order[k % min(len(order), 4)])] if rng.random() < 0.8 else lanes[int(rng.integers(len(lanes)))]
            s_mid = float((mid - ln.p0_m) @ ln.direction) + rng.uniform(-spread, spread)
            speed = float(rng.uniform(v_lo, v_hi))
            direction = 1.0 if (kind == "car" or rng.random() < 0.5) else -1.0
            s = s_mid + direction * speed * (times - duration / 2.0)
            pos = ln.p0_m[None, :] + s[:, None] * ln.direction[None, :]
            heading = math.degrees(math.atan2(direction * ln.direction[1], direction * ln.direction[0]))
            tracks.append(AgentTrack(next_id, kind, pos, np.full(n_frames, heading), speed))
            palette = _CAR_RGB if kind == "car" else _SHIRT_RGB
            looks.append((np.array(palette[int(rng.integers(len(palette)))], np.float32),
                          float(rng.uniform(1.55, 1.9))))
            next_id += 1

    frames: list[SimFrame] = []
    from tqdm import tqdm

    for i, t in enumerate(tqdm(times, desc="rendering", unit="frame", disable=not progress)):
        position = (vel[0] * t, vel[1] * t, cam.altitude_m + climb_mps * t)
        extra = []
        for tr, (rgb, height) in zip(tracks, looks):
            extra += _agent_solids(tr.kind, tr.agent_id, tr.positions_m[i], math.radians(tr.headings_deg[i]), rgb, height)
        frames.append(render_view(scene, cam, position, yaw_rate_dps * t, extra_solids=extra,
                                  noise_seed=int(seed) * 100_003 + i))

    from scipy import ndimage

    for tr in tracks:
        tr.boxes_xyxy = np.full((n_frames, 4), np.nan, np.float32)
        tr.visible_px = np.zeros(n_frames, np.int64)
        tr.foot_px = np.zeros((n_frames, 2))
    for i, f in enumerate(frames):
        # One pass per frame over the instance map: pixel counts and bounding slices of every id.
        ids = f.instance_ids
        counts = np.bincount(ids.ravel(), minlength=next_id)
        slices = ndimage.find_objects(ids, max_label=next_id - 1)
        for tr in tracks:
            n_px = int(counts[tr.agent_id])
            tr.visible_px[i] = n_px
            if n_px:
                rs, cs = slices[tr.agent_id - 1]
                tr.boxes_xyxy[i] = (cs.start - 0.5, rs.start - 0.5, cs.stop - 0.5, rs.stop - 0.5)
            uv, _ = f.project(np.array([[*tr.positions_m[i], 0.0]]))
            tr.foot_px[i] = uv[0]

    to_next = np.stack([ground_homography(frames[i], frames[i + 1]) for i in range(n_frames - 1)]) \
        if n_frames > 1 else np.zeros((0, 3, 3))
    to_first = np.stack([ground_homography(f, frames[0]) for f in frames])
    return Scenario(int(seed), float(fps), frames, tracks, to_next, to_first)
