import numpy as np
import pytest
from PIL import Image

from safeland import SafelandError
from safeland import io as sio


def test_read_image_modes(tmp_path):
    gray = tmp_path / "g.png"
    Image.fromarray(np.full((4, 5), 7, np.uint8)).save(gray)
    rgba = tmp_path / "a.png"
    Image.fromarray(np.full((4, 5, 4), 9, np.uint8)).save(rgba)
    deep = tmp_path / "d.png"
    Image.fromarray(np.array([[0, 1000], [2000, 4000]], np.uint16)).save(deep)
    assert sio.read_image(gray).shape == (4, 5, 3)
    assert sio.read_image(rgba)[0, 0].tolist() == [9, 9, 9]
    d = sio.read_image(deep)
    assert d.shape == (2, 2, 3) and d[1, 1, 0] == 255 and d[0, 0, 0] == 0


def test_corrupt_and_missing_images_give_one_clear_error(tmp_path):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    with pytest.raises(SafelandError, match="bad.jpg"):
        sio.read_image(bad)
    with pytest.raises(SafelandError, match="no such file"):
        sio.read_image(tmp_path / "missing.png")
    with pytest.raises(SafelandError, match="is a folder"):
        sio.read_image(tmp_path)


def test_label_image_keeps_ids_for_palette_png(tmp_path):
    p = tmp_path / "m.png"
    img = Image.fromarray(np.array([[0, 3], [11, 1]], np.uint8), mode="P")
    img.putpalette([0, 0, 0, 255, 0, 0] * 128)
    img.save(p)
    assert sio.read_label_image(p).tolist() == [[0, 3], [11, 1]]


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    dest = tmp_path / "out.json"
    with pytest.raises(RuntimeError):
        with sio.atomic_path(dest) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("boom")
    assert not dest.exists() and list(tmp_path.iterdir()) == []
    sio.write_json(dest, {"a": 1})
    assert dest.read_text().strip().startswith("{")


def test_out_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(SafelandError, match="not a folder"):
        sio.ensure_out_dir(f)


@pytest.mark.parametrize("text, message", [("a: [1", "not valid YAML"), ("- 1\n- 2\n", "mapping of sections")])
def test_yaml_config_errors_name_the_file(tmp_path, text, message):
    p = tmp_path / "cfg.yaml"
    p.write_text(text)
    with pytest.raises(SafelandError, match=message) as err:
        sio.read_yaml_mapping(p, "configs/x.yaml", "a, b")
    assert "cfg.yaml" in str(err.value)
    with pytest.raises(SafelandError, match="configs/x.yaml"):
        sio.read_yaml_mapping(tmp_path / "missing.yaml", "configs/x.yaml", "a, b")
    p.write_text("a: 1\n")
    assert sio.read_yaml_mapping(p, "configs/x.yaml", "a, b") == {"a": 1}
