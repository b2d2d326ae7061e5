"""Ray casting a `Scene` into one camera frame with exact depth, normals, classes and ranks.

Every pixel's ray (through the pixel's integer coordinates, the same convention as `Camera.K`) is
intersected with the ground plane Z = 0 and, inside each solid's projected bounding box, with that solid
(convex polyhedron: slab test over its planes; ellipsoid: a quadratic). The nearest hit wins. Depth,
normals, class ids and colours all come from that one hit, so they agree exactly. Shading is Lambertian
(sun + ambient) on top of world-anchored textures (static ground shadows are baked into the
ground albedo, see `world`), plus seeded sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.sim.world import ROOF, SKY, TREE, Scene, Solid, generate_scene, ranks_from_ids
from safeland.types import Camera


def rotation_world_from_camera(camera: Camera, yaw_deg: float = 0.0) -> np.ndarray:
    """3x3 float64: columns are the camera axes in world ENU.

    `yaw_deg` turns the camera counter-clockwise about world up (seen from above): 0 = image top points
    north (the `Camera` convention), 90 = image top points west.
    """
    a = math.radians(yaw_deg)
    rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return rz @ camera.rotation_world_from_camera()


@dataclass(eq=False)  # holds arrays: compare fields explicitly
class SimFrame:
    """One rendered frame with exact ground truth.

    Attributes:
        rgb: uint8 (H, W, 3).
        class_ids: uint8 (H, W), ids of safeland/labels/maps/sim.json (0 = sky).
        ranks: uint8 (H, W) safety ranks 0 (very unsafe) .. 4 (very safe), from class_ids via sim.json.
        depth_m: float32 (H, W) z-depth (along the optical axis) in metres; +inf where the ray sees sky.
        normals: float32 (H, W, 3) unit surface normals in the camera frame (OpenCV axes), facing the
            camera; NaN for sky.
        instance_ids: int32 (H, W), the solid's instance id (buildings, trees, cars, people), 0 = ground/sky.
        camera: intrinsics, altitude (camera height above the ground) and pitch.
        position_m: float64 (3,) camera centre in world ENU metres.
        yaw_deg: camera yaw (see `rotation_world_from_camera`).
        world: the Scene that was rendered (static geometry, rasters, lanes).
    """

    rgb: np.ndarray
    class_ids: np.ndarray
    ranks: np.ndarray
    depth_m: np.ndarray
    normals: np.ndarray
    instance_ids: np.ndarray
    camera: Camera
    position_m: np.ndarray
    yaw_deg: float
    world: Scene

    @property
    def rotation(self) -> np.ndarray:
        """3x3 world-from-camera rotation."""
        return rotation_world_from_camera(self.camera, self.yaw_deg)

    def up_in_camera(self) -> np.ndarray:
        """World zenith in camera coordinates (for `safeland.static.cues.inclination`)."""
        return self.rotation.T @ np.array([0.0, 0.0, 1.0])

    def project(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) to pixels: returns ((N, 2) float64 (x, y), (N,) z-depth)."""
        cam = (np.asarray(points_m, np.float64).reshape(-1, 3) - self.position_m) @ self.rotation
        K = self.camera.K
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2], K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]], -1)
        return uv, cam[:, 2]

    def backproject(self, x_px: np.ndarray, y_px: np.ndarray, depth_m: np.ndarray | None = None) -> np.ndarray:
        """World points (N, 3) of pixels, using this frame's depth at the (rounded) pixels unless given."""
        x = np.asarray(x_px, np.float64).ravel()
        y = np.asarray(y_px, np.float64).ravel()
        if depth_m is None:
            depth_m = self.depth_m[np.round(y).astype(int), np.round(x).astype(int)]
        z = np.asarray(depth_m, np.float64).ravel()
        K = self.camera.K
        cam = np.stack([(x - K[0, 2]) / K[0, 0] * z, (y - K[1, 2]) / K[1, 1] * z, z], -1)
        return cam @ self.rotation.T + self.position_m

    def ground_to_image(self) -> np.ndarray:
        """3x3 homography mapping ground-plane points (X, Y, 1) (world metres, Z = 0) to pixels."""
        R = self.rotation
        M = np.column_stack([R.T[:, 0], R.T[:, 1], -R.T @ self.position_m])
        return self.camera.K @ M


def _hit_convex(c: np.ndarray, dx, dy, dz, planes: np.ndarray):
    """Ray / convex polyhedron: (hit bool, t float64, face index) over a window of rays."""
    t_in = np.full(dx.shape, -np.inf, np.float32)
    t_out = np.full(dx.shape, np.inf, np.float32)
    face = np.zeros(dx.shape, np.int16)
    for i, (nx, ny, nz, off) in enumerate(planes):
        den = dx * nx + dy * ny + dz * nz
        num = np.float32(off - (nx * c[0] + ny * c[1] + nz * c[2]))
        nx, ny, nz = np.float32(nx), np.float32(ny), np.float32(nz)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = num / den
        enter = (den < 0) & (tt > t_in)
        t_in = np.where(enter, tt, t_in)
        face[enter] = i
        np.minimum(t_out, np.where(den > 0, tt, np.float32(np.inf)), out=t_out)
        if num < 0:  # outside this face's half-space: rays parallel to it never get in
            t_out[den == 0] = -np.inf
    hit = (t_in <= t_out) & (t_in > 1e-6)
    return hit, t_in, face


def _contains(solid: Solid, p: np.ndarray) -> bool:
    if not np.all((p >= solid.aabb[0]) & (p <= solid.aabb[1])):
        return False
    if solid.planes is not None:
        return bool(np.all(solid.planes[:, :3] @ p <= solid.planes[:, 3]))
    q = (p - solid.center) / solid.radii
    return bool(q @ q <= 1.0)


def _hit_ellipsoid(c: np.ndarray, solid: Solid, dx, dy, dz):
    """Ray / ellipsoid: (hit bool, t float64) over a window of rays."""
    r = solid.radii
    o = ((c - solid.center) / r).astype(np.float32)
    ex, ey, ez = dx * np.float32(1 / r[0]), dy * np.float32(1 / r[1]), dz * np.float32(1 / r[2])
    a = ex * ex + ey * ey + ez * ez
    b = 2.0 * (ex * o[0] + ey * o[1] + ez * o[2])
    cc = np.float32(o @ o - 1.0)
    disc = b * b - 4.0 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    hit = (disc >= 0) & (t > 1e-6)
    return hit, t


_BOX_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], bool)
_BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]])
_NEAR_M = 1e-3


def _object_windows(solids: Sequence[Solid], c: np.ndarray, R: np.ndarray, K: np.ndarray, w: int, h: int):
    """Pixel window (r0, r1, c0, c1) of each solid's projected (oriented) bounding box, None when not in view.

    The box is first clipped to the half-space in front of the camera: the clipped polytope's vertices are
    the box corners in front plus the box edges' crossings of the near plane, so the bounding rectangle of
    their projections is exact even for boxes that straddle the camera plane (pitched views).
    """
    if not solids:
        return []
    boxes = [s.corners if s.corners is not None else np.where(_BOX_CORNERS, s.aabb[1], s.aabb[0]) for s in solids]
    corners = (np.stack(boxes) - c) @ R  # (M, 8, 3) camera frame
    a, b = corners[:, _BOX_EDGES[:, 0]], corners[:, _BOX_EDGES[:, 1]]  # (M, 12, 3)
    za, zb = a[..., 2], b[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_cut = (_NEAR_M - za) / (zb - za)
    crosses = (za - _NEAR_M) * (zb - _NEAR_M) < 0
    cut = a + np.clip(np.nan_to_num(s_cut), 0, 1)[..., None] * (b - a)
    pts = np.concatenate([corners, cut], axis=1)  # (M, 20, 3)
    ok = np.concatenate([corners[..., 2] >= _NEAR_M, crosses], axis=1)
    z = np.where(ok, pts[..., 2], 1.0)
    u = np.where(ok, K[0, 0] * pts[..., 0] / z + K[0, 2], np.nan)
    v = np.where(ok, K[1, 1] * pts[..., 1] / z + K[1, 2], np.nan)
    out = []
    any_ok = ok.any(axis=1)
    with np.errstate(invalid="ignore"):
        umin, umax = np.nanmin(np.where(any_ok[:, None], u, 0), 1), np.nanmax(np.where(any_ok[:, None], u, 0), 1)
        vmin, vmax = np.nanmin(np.where(any_ok[:, None], v, 0), 1), np.nanmax(np.where(any_ok[:, None], v, 0), 1)
    for i in range(len(solids)):
        if not any_ok[i]:
            out.append(None)  # entirely behind the camera
            continue
        c0 = max(int(math.floor(max(umin[i], -1e6))) - 1, 0)
        c1 = min(int(math.ceil(min(umax[i], 1e6))) + 2, w)
        r0 = max(int(math.floor(max(vmin[i], -1e6))) - 1, 0)
        r1 = min(int(math.ceil(min(vmax[i], 1e6))) + 2, h)
        out.append((r0, r1, c0, c1) if (c0 < c1 and r0 < r1) else None)
    return out


def render_view(scene: Scene, camera: Camera, position_m: Sequence[float] | None = None, yaw_deg: float = 0.0,
                extra_solids: Iterable[Solid] = (), noise_seed: int | None = 0, noise_std: float = 2.0) -> SimFrame:
    """Render `scene` (plus e.g. moving agents) from a camera pose.

    Args:
        scene: the static world.
        camera: intrinsics and pitch; its altitude is the default camera height.
        position_m: camera centre (x, y, z) in world metres; default (0, 0, camera.altitude_m).
        yaw_deg: rotation about world up (see `rotation_world_from_camera`).
        extra_solids: solids added for this frame only (agents).
        noise_seed: seed of the sensor noise (None = no noise).
        noise_std: sensor noise standard deviation in 8-bit levels.

    Returns:
        SimFrame.
    """
    c = _camera_centre(camera, position_m)
    R = rotation_world_from_camera(camera, yaw_deg)
    rays = _pixel_rays(camera, R, c)
    hits = _cast_solids(list(scene.solids) + list(extra_solids), c, R, camera.K, rays)
    rgb, class_ids = _shade(scene, c, rays, hits, noise_seed, noise_std)
    sky = ~np.isfinite(rays.t)
    normals = _normals_in_camera(R, hits.nrm, sky)
    cam = Camera(camera.width_px, camera.height_px, camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px,
                 float(c[2]), camera.pitch_deg)
    return SimFrame(rgb=rgb, class_ids=class_ids.astype(np.uint8), ranks=ranks_from_ids(class_ids), depth_m=rays.t,
                    normals=normals, instance_ids=hits.inst, camera=cam, position_m=c.copy(), yaw_deg=float(yaw_deg),
                    world=scene)


def _camera_centre(camera: Camera, position_m: Sequence[float] | None) -> np.ndarray:
    """float64 (3,) camera centre: `position_m`, by default above the origin at the camera's altitude."""
    if position_m is None:
        if camera.altitude_m is None:
            raise SafelandError("the simulator needs the camera altitude: give the camera its altitude_m")
        position_m = (0.0, 0.0, float(camera.altitude_m))
    c = np.asarray(position_m, np.float64)
    if c.shape != (3,) or not np.isfinite(c).all() or c[2] <= 0:
        raise SafelandError(f"camera position must be a finite (x, y, z) with z > 0 metres, got {position_m}")
    return c


@dataclass(eq=False)
class _Rays:
    """Per-pixel world ray directions (dx, dy, dz; unit camera-z component, float32 (H, W)) and the ray
    parameter t of the nearest hit so far (= z-depth; +inf for sky), updated in place by `_cast_solids`."""

    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    t: np.ndarray


@dataclass(eq=False)
class _Hits:
    """What the rays hit among the solids: instance ids int32 (H, W), classes uint8 (H, W) (0 = no solid),
    world normals float32 (3, H, W) (up where no solid) and solid colours float32 (3, H, W)."""

    inst: np.ndarray
    cls_obj: np.ndarray
    nrm: np.ndarray
    col: np.ndarray


def _pixel_rays(camera: Camera, R: np.ndarray, c: np.ndarray) -> _Rays:
    """Rays through every pixel, with t set to their hit of the ground plane Z = 0."""
    h, w = camera.height_px, camera.width_px
    K = camera.K
    # float32 per-pixel geometry: 2 um at 30 m, and twice as fast as float64 on a laptop CPU.
    xn = ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)
    yn = ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)
    Rf = R.astype(np.float32)
    # World ray directions with unit camera-z component, so the ray parameter t is the z-depth.
    dx = Rf[0, 0] * xn[None, :] + (Rf[0, 1] * yn[:, None] + Rf[0, 2])
    dy = Rf[1, 0] * xn[None, :] + (Rf[1, 1] * yn[:, None] + Rf[1, 2])
    dz = Rf[2, 0] * xn[None, :] + (Rf[2, 1] * yn[:, None] + Rf[2, 2])
    with np.errstate(divide="ignore"):
        t = np.where(dz < 0, np.float32(-c[2]) / np.minimum(dz, np.float32(-1e-30)), np.float32(np.inf))
    return _Rays(dx, dy, dz, t)


def _cast_solids(solids: list[Solid], c: np.ndarray, R: np.ndarray, K: np.ndarray, rays: _Rays) -> _Hits:
    """Intersect the rays with every solid in view; the nearest hit wins (rays.t is lowered in place)."""
    h, w = rays.t.shape
    inst = np.zeros((h, w), np.int32)
    cls_obj = np.zeros((h, w), np.uint8)  # class of the solid hit (0 = none)
    nrm = np.zeros((3, h, w), np.float32)
    nrm[2] = 1.0
    col = np.zeros((3, h, w), np.float32)
    boxes = np.stack([s.aabb for s in solids]) if solids else np.zeros((0, 2, 3))
    near = np.flatnonzero(np.all((c >= boxes[:, 0]) & (c <= boxes[:, 1]), axis=1))
    for solid in (solids[i] for i in near):
        if _contains(solid, c):
            raise SafelandError(f"the camera at {np.round(c, 2).tolist()} m is inside a {solid.kind}; "
                                "fly higher (altitude_m) or elsewhere")
    for solid, win in zip(solids, _object_windows(solids, c, R, K, w, h)):
        if win is None:
            continue
        r0, r1, c0, c1 = win
        wx, wy, wz = rays.dx[r0:r1, c0:c1], rays.dy[r0:r1, c0:c1], rays.dz[r0:r1, c0:c1]
        tw = rays.t[r0:r1, c0:c1]
        if solid.planes is not None:
            hit, th, face = _hit_convex(c, wx, wy, wz, solid.planes)
            closer = hit & (th < tw)
            if not closer.any():
                continue
            face = face[closer]
            n_world = solid.planes[face, :3].T
            k = solid.plane_class[face]
            if solid.kind == "building":
                rgb = np.where(k[None] == ROOF, solid.color[:, None], np.asarray(solid.info["wall_rgb"], np.float32)[:, None])
            else:
                rgb = np.repeat(solid.color[:, None], k.size, 1)
        else:
            hit, th = _hit_ellipsoid(c, solid, wx, wy, wz)
            closer = hit & (th < tw)
            if not closer.any():
                continue
            p = c[:, None] + th[closer][None] * np.stack([wx[closer], wy[closer], wz[closer]])
            g = (p - solid.center[:, None]) / (solid.radii[:, None] ** 2)
            n_world = g / np.linalg.norm(g, axis=0, keepdims=True)
            k = np.full(n_world.shape[1], solid.class_id, np.uint8)
            rgb = np.repeat(solid.color[:, None], k.size, 1)
        tw[closer] = th[closer]
        inst[r0:r1, c0:c1][closer] = solid.instance_id
        cls_obj[r0:r1, c0:c1][closer] = k
        for ch in range(3):
            nrm[ch, r0:r1, c0:c1][closer] = n_world[ch]
            col[ch, r0:r1, c0:c1][closer] = rgb[ch]
    return _Hits(inst, cls_obj, nrm, col)


def _shade(scene: Scene, c: np.ndarray, rays: _Rays, hits: _Hits, noise_seed: int | None,
           noise_std: float) -> tuple[np.ndarray, np.ndarray]:
    """The frame's colours (uint8 (H, W, 3)) and class ids (H, W): world-anchored textures, Lambertian
    shading, a sky ramp and sensor noise."""
    dx, dy, dz, t = rays.dx, rays.dy, rays.dz, rays.t
    h, w = t.shape
    sky = ~np.isfinite(t)
    on_obj = hits.cls_obj > 0
    ts = np.where(sky, np.float32(0.0), t)
    px, py, pz = np.float32(c[0]) + ts * dx, np.float32(c[1]) + ts * dy, np.float32(c[2]) + ts * dz
    # World-anchored texture lookups (ground rasters; solids use the detail field sheared by height so
    # walls get vertical variation). Coordinates are clipped to stay inside remap's fixed-point range.
    n_cells = scene.ground_class.shape[0]
    gx, gy = scene.cell_of(px, py)
    lim = np.float32(8.0 * n_cells)
    mx = np.clip(gx.astype(np.float32), -lim, lim)
    my = np.clip(gy.astype(np.float32), -lim, lim)
    ground_cls = cv2.remap(scene.ground_class, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
    ground_rgb = cv2.remap(scene.ground_albedo, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    ground_planes = cv2.split(ground_rgb)
    # Texture detail for solids (ground pixels have their own albedo); sheared by height so that walls
    # vary vertically too.
    dxc, dyc = scene.cell_of(px + np.float32(0.37) * pz, py - np.float32(0.61) * pz)
    detail = cv2.remap(scene.detail, np.clip(dxc.astype(np.float32), -lim, lim),
                       np.clip(dyc.astype(np.float32), -lim, lim), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    class_ids = np.where(on_obj, hits.cls_obj, ground_cls)
    class_ids[sky] = SKY
    sun, nrm = scene.sun, hits.nrm
    lam = np.maximum(nrm[0] * sun[0] + nrm[1] * sun[1] + nrm[2] * sun[2], 0.0)
    shade = (np.float32(0.45) + np.float32(0.55) * lam) * np.float32(1.0 / (0.45 + 0.55 * sun[2]))  # ground keeps its albedo
    tex_amp = np.where(class_ids == TREE, np.float32(0.45), np.float32(0.18))
    obj_tex = np.float32(1.0) + tex_amp * detail
    any_sky = bool(sky.any())
    if any_sky:
        up = np.clip(dz * (np.float32(3.0) / np.sqrt(dx * dx + dy * dy + dz * dz)), 0, 1)  # elevation ramp
    # Sensor noise: one luminance field shared by the channels (a third of the cost of per-channel noise).
    grain = np.float32(0.5)
    if noise_seed is not None and noise_std > 0:
        grain = np.random.default_rng(noise_seed).standard_normal((h, w), dtype=np.float32)
        grain *= np.float32(noise_std)
        grain += np.float32(0.5)  # rounding offset for the uint8 cast
    planes = []
    for ch, (horizon, zenith) in enumerate(((205, 120), (220, 165), (235, 225))):
        v = np.where(on_obj, hits.col[ch] * obj_tex, ground_planes[ch])
        v *= shade
        if any_sky:
            v = np.where(sky, np.float32(horizon) + np.float32(zenith - horizon) * up, v)
        v += grain
        planes.append(v)
    return cv2.merge([np.clip(v, 0, 255).astype(np.uint8) for v in planes]), class_ids


def _normals_in_camera(R: np.ndarray, nrm: np.ndarray, sky: np.ndarray) -> np.ndarray:
    """World normals (3, H, W) to the camera frame, n_cam = R^T n_world: float32 (H, W, 3), NaN for sky."""
    n_planes = []
    for i in range(3):
        a = np.float32(R[0, i]) * nrm[0] + np.float32(R[1, i]) * nrm[1] + np.float32(R[2, i]) * nrm[2]
        a[sky] = np.nan
        n_planes.append(a)
    return cv2.merge(n_planes)


def _size(size_px) -> tuple[int, int]:
    if isinstance(size_px, (int, np.integer)):
        return int(size_px), int(size_px)
    try:
        w, h = (int(v) for v in size_px)
    except (TypeError, ValueError):
        raise SafelandError(f"size_px must be N or (width, height) pixels, got {size_px!r}") from None
    if not (8 <= w <= 8192 and 8 <= h <= 8192):
        raise SafelandError(f"size_px must be between 8 and 8192 pixels per side, got {w}x{h}")
    return w, h


def make_camera(size_px=(512, 512), camera: Camera | None = None, altitude_m: float = 30.0, pitch_deg: float = 0.0,
                hfov_deg: float = 60.0) -> Camera:
    """The camera `render_scene` uses: `camera` as given (its altitude defaulting to altitude_m), or one
    built from size, field of view, altitude and pitch."""
    if camera is not None:
        if camera.altitude_m is None:
            return Camera(camera.width_px, camera.height_px, camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px,
                          float(altitude_m), camera.pitch_deg)
        return camera
    w, h = _size(size_px)
    return Camera.from_fov(w, h, hfov_deg, altitude_m=float(altitude_m), pitch_deg=float(pitch_deg))


def render_scene(seed: int = 0, size_px=(512, 512), camera: Camera | None = None, altitude_m: float = 30.0,
                 pitch_deg: float = 0.0, hfov_deg: float = 60.0) -> SimFrame:
    """Render one static frame of the seeded world, the camera above the world origin looking north.

    Args:
        seed: world seed (also seeds the sensor noise).
        size_px: (width, height) in pixels, or one int for a square image.
        camera: full camera; when given, size_px, pitch_deg and hfov_deg are ignored.
        altitude_m: camera height above the ground in metres (if `camera` has none).
        pitch_deg: optical axis angle from nadir, [0, 90).
        hfov_deg: horizontal field of view in degrees.

    Returns:
        SimFrame.
    """
    cam = make_camera(size_px, camera, altitude_m, pitch_deg, hfov_deg)
    return render_view(generate_scene(seed), cam, (0.0, 0.0, float(cam.altitude_m)), 0.0, noise_seed=seed)
