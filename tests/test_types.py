import math

import numpy as np
import pytest

from safeland import Camera, SafelandError, SafetyMap


def test_nadir_camera_up_vector_and_gsd():
    cam = Camera.from_fov(1000, 800, 90.0, altitude_m=50.0)
    assert np.allclose(cam.up_in_camera(), [0, 0, -1])
    assert cam.fx_px == pytest.approx(500.0)
    assert cam.gsd_m() == pytest.approx(0.1)


def test_pitched_camera_up_vector_follows_pitch():
    cam = Camera.from_fov(640, 480, 60.0, altitude_m=10.0, pitch_deg=30.0)
    t = math.radians(30)
    assert np.allclose(cam.up_in_camera(), [0, -math.sin(t), -math.cos(t)])
    r = cam.rotation_world_from_camera()
    assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)


@pytest.mark.parametrize("kwargs", [dict(altitude_m=0.0), dict(altitude_m=-3.0), dict(pitch_deg=95.0)])
def test_camera_rejects_bad_values(kwargs):
    with pytest.raises(SafelandError):
        Camera.from_fov(100, 100, 60.0, **kwargs)


def test_gsd_camera_and_fov_errors():
    assert Camera.from_gsd(100, 100, 0.05).gsd_m() == pytest.approx(0.05)
    with pytest.raises(SafelandError):
        Camera.from_gsd(100, 100, 0.0)
    with pytest.raises(SafelandError):
        Camera.from_fov(100, 100, 0.0)


def test_safety_map_from_ranks_and_validation():
    m = SafetyMap.from_ranks(np.array([[0, 2, 4, 255]], np.uint8))
    assert np.allclose(m.score, [[0, 0.5, 1.0, 0.0]])
    with pytest.raises(SafelandError):
        SafetyMap(score=np.array([[np.nan]]))
    with pytest.raises(SafelandError):
        SafetyMap(score=np.zeros((2, 2)), ranks=np.zeros((3, 3), np.uint8))


def test_import_is_light_and_submodules_load_on_use():
    import subprocess
    import sys

    code = "import sys, safeland; assert 'torch' not in sys.modules; safeland.labels.to_ranks; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"
    import safeland
    with pytest.raises(AttributeError):
        safeland.no_such_module
