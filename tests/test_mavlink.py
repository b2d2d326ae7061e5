"""MAVLink LANDING_TARGET output, received by a pymavlink endpoint on loopback (127.0.0.1 only)."""

from __future__ import annotations

import argparse
import json
import math
import os
import socket

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.landing import LandingSpec, select_sites
from safeland.landing.mavlink import landing_target_fields, parse_endpoint, send_landing_target
from safeland.types import Camera, LandingSite, SafetyMap

os.environ.setdefault("MAVLINK20", "1")  # LANDING_TARGET's position fields are MAVLink 2 extensions
mavutil = pytest.importorskip("pymavlink.mavutil")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _receiver():
    port = _free_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    return conn, port


def test_endpoint_parsing():
    assert parse_endpoint("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_endpoint("udpout:localhost:5760") == ("localhost", 5760)
    for bad in ("127.0.0.1:14550", "udpin:127.0.0.1:14550", "udpout:127.0.0.1", "udpout:127.0.0.1:70000",
                "tcp:127.0.0.1:5760"):
        with pytest.raises(SafelandError, match="udpout:HOST:PORT"):
            parse_endpoint(bad)


def test_fields_by_hand():
    cam = Camera.from_fov(640, 480, 90.0, altitude_m=12.0)  # f = 320 px, principal point (320, 240)
    site = LandingSite(center_px=(420.0, 200.0), radius_px=25.0, score=0.9, min_rank=4, mean_rank=4.0,
                       confidence=0.95, center_m=(3.75, 1.5), radius_m=0.94, ellipse_px=(25.0, 25.0, 0.0))
    f = landing_target_fields(site, cam, time_usec=123)
    assert f["angle_x"] == pytest.approx(math.atan(100 / 320))
    assert f["angle_y"] == pytest.approx(math.atan(-40 / 320))
    assert f["size_x"] == pytest.approx(2 * math.atan(25 / 320))
    assert (f["x"], f["y"], f["z"]) == pytest.approx((1.5, 3.75, 12.0))  # forward = north, right = east, down
    assert f["distance"] == pytest.approx(math.sqrt(1.5 ** 2 + 3.75 ** 2 + 12.0 ** 2))
    assert f["position_valid"] == 1 and f["frame"] == 12 and f["time_usec"] == 123
    no_alt = Camera.from_fov(640, 480, 90.0)
    site.center_m = None
    g = landing_target_fields(site, no_alt)
    assert g["position_valid"] == 0 and g["distance"] == 0.0 and g["angle_x"] == f["angle_x"]
    with pytest.raises(SafelandError, match="needs the camera intrinsics"):
        landing_target_fields(site, None)


def test_landing_target_received_on_loopback():
    cam = Camera.from_fov(320, 240, 90.0, altitude_m=10.0)  # f = 160 px -> 0.0625 m/px
    ranks = np.zeros((240, 320), np.uint8)
    yy, xx = np.mgrid[:240, :320]
    ranks[(xx - 240) ** 2 + (yy - 60) ** 2 <= 40 ** 2] = 4
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(camera=cam, footprint_m=3.0, margin_m=0.5))
    site = sel.best
    assert site.center_px == (240.0, 60.0)
    rx, port = _receiver()
    try:
        sent = send_landing_target(f"udpout:127.0.0.1:{port}", site, cam, time_usec=42)
        msg = rx.recv_match(type="LANDING_TARGET", blocking=True, timeout=5)
    finally:
        rx.close()
    assert msg is not None, "no LANDING_TARGET arrived on loopback"
    assert msg.time_usec == 42
    assert msg.angle_x == pytest.approx(math.atan(80 / 160), abs=1e-6)
    assert msg.angle_y == pytest.approx(math.atan(-60 / 160), abs=1e-6)
    assert msg.x == pytest.approx(60 * 0.0625, abs=1e-4) and msg.y == pytest.approx(80 * 0.0625, abs=1e-4)
    assert msg.z == pytest.approx(10.0) and msg.position_valid == 1
    assert msg.distance == pytest.approx(sent["distance"], rel=1e-6)
    assert msg.get_srcComponent() == 191


def test_map_sites_sends_mavlink(tmp_path):
    from safeland.cli.sites import add_site_arguments, handle_sites

    p = argparse.ArgumentParser()
    add_site_arguments(p)
    rx, port = _receiver()
    try:
        args = p.parse_args(["--sites", "--altitude-m", "10", "--fov-deg", "90", "--footprint-m", "2",
                             "--mavlink", f"udpout:127.0.0.1:{port}"])
        handle_sites(args, np.zeros((240, 320, 3), np.uint8), SafetyMap.from_ranks(np.full((240, 320), 4, np.uint8)),
                     tmp_path, "f")
        msg = rx.recv_match(type="LANDING_TARGET", blocking=True, timeout=5)
    finally:
        rx.close()
    doc = json.loads((tmp_path / "f_sites.json").read_text())
    assert msg is not None and doc["mavlink"]["sent"] is True
    assert msg.angle_x == pytest.approx(doc["mavlink"]["landing_target"]["angle_x"], abs=1e-6)
    # A uniform map: the best site is under the nadir point, so the angles are ~0.
    assert abs(msg.angle_x) < 0.01 and abs(msg.angle_y) < 0.01
    # Without intrinsics there is no angle to send.
    args = p.parse_args(["--sites", "--gsd-m", "0.05", "--mavlink", f"udpout:127.0.0.1:{port}"])
    with pytest.raises(SafelandError, match="intrinsics"):
        handle_sites(args, np.zeros((40, 40, 3), np.uint8), SafetyMap.from_ranks(np.full((40, 40), 4, np.uint8)),
                     tmp_path, "g")
