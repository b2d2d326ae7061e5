"""Ground-plane geometry for landing-site selection: image <-> ground, rectification, projected discs.

All ground coordinates are metres on the flat ground plane in the local ENU frame of `safeland.types`:
(east, north) relative to the point directly below the camera (the nadir point). Image coordinates are
pixels (x = column, y = row) of the safety map.

The mapping between ground and image is a homography for a pinhole camera over flat ground:
a ground point P = (E, N, 0) seen from C = (0, 0, h) projects to x ~ K R_cw (P - C), and
P - C = M (E, N, 1) with M = [[1,0,0],[0,1,0],[0,0,-h]], so H_img_from_ground = K R_cw M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.types import Camera


def camera_for_shape(camera: Camera, shape: tuple[int, int]) -> Camera:
    """The same camera with intrinsics rescaled to a map of `shape` (H, W) (maps may be resized images)."""
    h_px, w_px = int(shape[0]), int(shape[1])
    if (w_px, h_px) == (camera.width_px, camera.height_px):
        return camera
    sx, sy = w_px / camera.width_px, h_px / camera.height_px
    return replace(camera, width_px=w_px, height_px=h_px, fx_px=camera.fx_px * sx, fy_px=camera.fy_px * sy,
                   cx_px=camera.cx_px * sx, cy_px=camera.cy_px * sy)


def img_from_ground(camera: Camera) -> np.ndarray:
    """3x3 float64 homography mapping ground (east_m, north_m, 1) to image (x_px, y_px, 1)."""
    if camera.altitude_m is None:
        raise SafelandError("the camera altitude is unknown: give the camera its altitude_m (or gsd_m for a nadir "
                            "camera)")
    m = np.diag([1.0, 1.0, -float(camera.altitude_m)])
    return camera.K @ camera.rotation_world_from_camera().T @ m


def apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 3x3 homography to (N, 2) points; points mapped to infinity or behind come back as NaN."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    hom = np.c_[pts, np.ones(len(pts))] @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = hom[:, :2] / hom[:, 2:3]
    out[~np.isfinite(out).all(axis=1)] = np.nan
    return out


def image_to_ground(camera: Camera, pts_px: np.ndarray) -> np.ndarray:
    """Ground (east_m, north_m) of image points (N, 2) px; rays at or above the horizon give NaN."""
    pts_px = np.asarray(pts_px, dtype=np.float64).reshape(-1, 2)
    rays_c = np.c_[pts_px, np.ones(len(pts_px))] @ np.linalg.inv(camera.K).T
    rays_w = rays_c @ camera.rotation_world_from_camera().T
    out = np.full((len(pts_px), 2), np.nan)
    down = rays_w[:, 2] < -1e-9  # only rays that go down meet the ground in front of the camera
    t = float(camera.altitude_m) / -rays_w[down, 2]
    out[down] = rays_w[down, :2] * t[:, None]
    return out


def ground_to_image(camera: Camera, pts_m: np.ndarray) -> np.ndarray:
    """Image (x_px, y_px) of ground points (N, 2) m; points behind the camera give NaN."""
    pts_m = np.asarray(pts_m, dtype=np.float64).reshape(-1, 2)
    rel = np.c_[pts_m, np.full(len(pts_m), -float(camera.altitude_m))]
    cam = rel @ camera.rotation_world_from_camera()  # world -> camera: R_cw @ v == v @ R_wc
    out = np.full((len(pts_m), 2), np.nan)
    front = cam[:, 2] > 1e-9
    proj = cam[front] @ camera.K.T
    out[front] = proj[:, :2] / proj[:, 2:3]
    return out


def circle_points(center: tuple[float, float], radius: float, n: int = 72) -> np.ndarray:
    """(n, 2) points on a circle, counter-clockwise from +x."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.c_[center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)]


def projected_ellipse(h_img_from_ground: np.ndarray, center_m: tuple[float, float],
                      radius_m: float) -> tuple[tuple[float, float], tuple[float, float, float]]:
    """Exact image ellipse of a ground disc, from the conic x^T H^-T Q H^-1 x = 0.

    Args:
        h_img_from_ground: 3x3 homography ground (m) -> image (px).
        center_m: disc centre (east, north) in metres.
        radius_m: disc radius in metres (> 0).

    Returns:
        ((cx_px, cy_px), (semi_axis_1_px, semi_axis_2_px, angle_deg)): the ellipse centre (which is not the
        image of the disc centre under perspective) and its semi-axes; axis 1 points at `angle_deg` from the
        image x-axis, chosen within (-45, 45] so a disc seen straight on reports (x, y, 0) as cv2.ellipse expects.
    """
    e0, n0 = center_m
    q_ground = np.array([[1.0, 0.0, -e0], [0.0, 1.0, -n0], [-e0, -n0, e0 * e0 + n0 * n0 - radius_m ** 2]])
    h_inv = np.linalg.inv(h_img_from_ground)
    q = h_inv.T @ q_ground @ h_inv
    q = (q + q.T) / 2.0
    a2 = q[:2, :2]
    b = q[:2, 2]
    centre = -np.linalg.solve(a2, b)
    f0 = float(q[2, 2] + b @ centre)
    evals, evecs = np.linalg.eigh(a2 / -f0)
    if not (evals > 0).all():
        raise SafelandError("the landing disc does not project to an ellipse (it crosses the horizon); "
                            "lower pitch_deg or the search range")
    semi = 1.0 / np.sqrt(evals)
    angles = np.degrees(np.arctan2(evecs[1], evecs[0]))  # angle of each eigenvector (columns)
    angles = (angles + 90.0) % 180.0 - 90.0  # fold to [-90, 90)
    # Axis 1 = the eigenvector nearest the image x-axis.
    i = int(np.argmin(np.abs(angles)))
    j = 1 - i
    ang = float(angles[i])
    if ang <= -45.0:
        ang += 90.0
        i, j = j, i
    return (float(centre[0]), float(centre[1])), (float(semi[i]), float(semi[j]), ang)


@dataclass(frozen=True)
class GroundGrid:
    """A north-up raster on the ground plane: cell (col, row) has centre (e0 + col*res, n0 - row*res) m.

    Attributes:
        e0_m, n0_m: ground coordinates of the centre of cell (0, 0) (north-west corner cell).
        gsd_m: metres per cell along both axes.
        width, height: grid size in cells.
    """

    e0_m: float
    n0_m: float
    gsd_m: float
    width: int
    height: int

    @property
    def ground_from_grid(self) -> np.ndarray:
        return np.array([[self.gsd_m, 0.0, self.e0_m], [0.0, -self.gsd_m, self.n0_m], [0.0, 0.0, 1.0]])

    def to_ground(self, pts: np.ndarray) -> np.ndarray:
        return apply_h(self.ground_from_grid, pts)

    def to_grid(self, pts_m: np.ndarray) -> np.ndarray:
        return apply_h(np.linalg.inv(self.ground_from_grid), pts_m)


def ground_grid_for(camera: Camera, max_range_m: float | None = None, max_cells: int | None = None) -> GroundGrid:
    """The ground raster that covers what the (pitched) camera sees, at about its centre GSD.

    The seen area is the projection of the image; rays near the horizon reach very far, so the area is cut at
    `max_range_m` from the nadir point (default 10 x altitude). The resolution starts at the camera's GSD at
    the image centre and is coarsened only if the raster would exceed `max_cells` (default 4 x the image's
    pixel count), which bounds memory and time.
    """
    h = float(camera.altitude_m)
    max_range_m = 10.0 * h if max_range_m is None else float(max_range_m)
    max_cells = 4 * camera.width_px * camera.height_px if max_cells is None else int(max_cells)
    xs = np.linspace(0, camera.width_px - 1, 65)
    ys = np.linspace(0, camera.height_px - 1, 65)
    gx, gy = np.meshgrid(xs, ys)
    g = image_to_ground(camera, np.c_[gx.ravel(), gy.ravel()])
    g = g[np.isfinite(g).all(axis=1)]
    if len(g) == 0:
        raise SafelandError("the camera sees no ground (the whole image is above the horizon); lower pitch_deg")
    g = np.clip(g, -max_range_m, max_range_m)
    e_min, n_min = g.min(axis=0)
    e_max, n_max = g.max(axis=0)
    res = camera.gsd_m()
    w = int(math.ceil((e_max - e_min) / res)) + 1
    hh = int(math.ceil((n_max - n_min) / res)) + 1
    if w * hh > max_cells:
        res *= math.sqrt(w * hh / max_cells)
        w = int(math.ceil((e_max - e_min) / res)) + 1
        hh = int(math.ceil((n_max - n_min) / res)) + 1
    return GroundGrid(float(e_min), float(n_max), float(res), w, hh)


def warp_to_grid(array: np.ndarray, h_img_from_grid: np.ndarray, grid: GroundGrid, nearest: bool,
                 fill: float) -> np.ndarray:
    """Resample an image-space (H, W) map onto the ground grid; cells outside the image get `fill`."""
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    src = np.ascontiguousarray(array)
    if src.dtype == np.bool_:
        src = src.astype(np.uint8)
    out = cv2.warpPerspective(src, h_img_from_grid, (grid.width, grid.height), flags=flags,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
    # Ground cells behind the camera have homogeneous w <= 0 and would otherwise be sampled from the
    # mirrored image point; they are not seen, so they get the fill value.
    cols = np.arange(grid.width, dtype=np.float64)[None, :]
    rows = np.arange(grid.height, dtype=np.float64)[:, None]
    w = h_img_from_grid[2, 0] * cols + h_img_from_grid[2, 1] * rows + h_img_from_grid[2, 2]
    out[w <= 1e-12] = fill
    return out
