"""MAVLink output: the best landing site as a LANDING_TARGET message (optional extra `mavlink`, pymavlink).

Field conventions (MAVLink common.xml LANDING_TARGET, frame MAV_FRAME_BODY_FRD):
- angle_x, angle_y (rad): offset of the site centre from the image centre through the camera intrinsics,
  atan((u - cx) / fx) and atan((v - cy) / fy); positive = right / down in the image.
- distance (m): straight-line range from the camera to the site centre on the ground (0 when not metric).
- size_x, size_y (rad): angular size of the footprint ellipse, 2 atan(semi-axis / focal length).
- x, y, z (m): the site relative to the vehicle, body frame forward-right-down. The image top is the vehicle's
  forward direction (the camera pitches forward), and the attitude is taken as level: forward = north_m,
  right = east_m, down = altitude. position_valid = 1 only when these are known (camera altitude given).
- type LANDING_TARGET_TYPE_VISION_OTHER, q = identity (unused).
"""

from __future__ import annotations

import math
import re
import time

from safeland.errors import SafelandError, missing_extra
from safeland.types import Camera, LandingSite

MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_OTHER = 3
MAV_COMP_ID_ONBOARD_COMPUTER = 191

_ENDPOINT = re.compile(r"^udpout:(?P<host>[A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """'udpout:HOST:PORT' -> (host, port); anything else is a SafelandError naming --mavlink."""
    m = _ENDPOINT.match(str(endpoint).strip())
    if not m or not (1 <= int(m.group("port")) <= 65535):
        raise SafelandError(f"endpoint {endpoint!r}: expected udpout:HOST:PORT, e.g. udpout:127.0.0.1:14550")
    return m.group("host").strip("[]"), int(m.group("port"))


def landing_target_fields(site: LandingSite, camera: Camera, time_usec: int | None = None) -> dict:
    """The LANDING_TARGET fields for a site seen by `camera` (pure; no pymavlink needed).

    Args:
        site: a site from `select_sites` on a map the size of `camera`'s image.
        camera: the camera intrinsics (and altitude for the metric fields).
        time_usec: timestamp in microseconds (default: now).

    Returns:
        dict of the message fields, keyed as pymavlink's `landing_target_send` arguments.
    """
    if camera is None:
        raise SafelandError("a LANDING_TARGET needs the camera intrinsics: pass a camera (with its altitude_m for "
                            "a position)")
    u, v = site.center_px
    angle_x = math.atan((u - camera.cx_px) / camera.fx_px)
    angle_y = math.atan((v - camera.cy_px) / camera.fy_px)
    if site.ellipse_px is not None:
        a_px, b_px = site.ellipse_px[0], site.ellipse_px[1]
    else:
        a_px = b_px = site.radius_px
    size_x = 2.0 * math.atan(a_px / camera.fx_px)
    size_y = 2.0 * math.atan(b_px / camera.fy_px)
    metric = site.center_m is not None and camera.altitude_m is not None
    if metric:
        east, north = site.center_m
        fwd, right, down = float(north), float(east), float(camera.altitude_m)
        distance = math.sqrt(fwd * fwd + right * right + down * down)
    else:
        fwd = right = down = distance = 0.0
    return {"time_usec": int(time.time() * 1e6) if time_usec is None else int(time_usec), "target_num": 0,
            "frame": MAV_FRAME_BODY_FRD, "angle_x": angle_x, "angle_y": angle_y, "distance": distance,
            "size_x": size_x, "size_y": size_y, "x": fwd, "y": right, "z": down, "q": [1.0, 0.0, 0.0, 0.0],
            "type": LANDING_TARGET_TYPE_VISION_OTHER, "position_valid": int(metric)}


def send_landing_target(endpoint: str, site: LandingSite, camera: Camera, time_usec: int | None = None,
                        source_system: int = 1, source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER) -> dict:
    """Send one LANDING_TARGET (MAVLink 2) for `site` to a UDP endpoint 'udpout:HOST:PORT'.

    Returns:
        The fields sent (see `landing_target_fields`).

    Raises:
        SafelandError: bad endpoint, pymavlink missing (extra `mavlink`), or the socket cannot send.
    """
    host, port = parse_endpoint(endpoint)
    fields = landing_target_fields(site, camera, time_usec)
    try:
        import os
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
    except ImportError:
        raise missing_extra("pymavlink", "mavlink") from None
    try:
        conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=source_system,
                                          source_component=source_component)
    except OSError as exc:
        raise SafelandError(f"endpoint {endpoint}: cannot open the UDP socket ({exc})") from None
    try:
        conn.mav.landing_target_send(**fields)
    except OSError as exc:
        raise SafelandError(f"endpoint {endpoint}: sending failed ({exc}); is the address reachable?") from None
    finally:
        conn.close()
    return fields
