"""Depth providers: dataset files and the transformers backend (wired with a tiny random model)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from safeland.static import cues
from safeland.cli import main
from safeland.errors import SafelandError


@pytest.fixture(scope="module")
def tiny_depth_model(tmp_path_factory):
    """A randomly initialised ~100k-parameter Depth Anything saved with save_pretrained (no download)."""
    transformers = pytest.importorskip("transformers")
    torch = pytest.importorskip("torch")
    folder = tmp_path_factory.mktemp("tiny_depth_anything")
    backbone = transformers.Dinov2Config(hidden_size=32, num_hidden_layers=4, num_attention_heads=2,
                                         intermediate_size=64, image_size=56, patch_size=14,
                                         out_features=["stage1", "stage2", "stage3", "stage4"],
                                         reshape_hidden_states=False)
    config = transformers.DepthAnythingConfig(backbone_config=backbone, fusion_hidden_size=16,
                                              neck_hidden_sizes=[8, 16, 16, 16], reassemble_hidden_size=32,
                                              head_hidden_size=8, patch_size=14)
    torch.manual_seed(0)
    model = transformers.DepthAnythingForDepthEstimation(config).eval()
    model.save_pretrained(folder)
    processor = transformers.DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=False,
                                               ensure_multiple_of=14)
    processor.save_pretrained(folder)
    return folder, model, processor


def _rgb(h=40, w=60, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_transformers_depth_wiring(tiny_depth_model):
    import torch

    folder, model, processor = tiny_depth_model
    provider = cues.TransformersDepth(folder, local_files_only=True)
    assert not provider.metric
    rgb = _rgb()
    depth = provider.estimate(rgb)
    assert depth.shape == (40, 60) and depth.dtype == np.float32
    assert np.isfinite(depth).all() and depth.min() > 0
    # Relative output: normalised inverse depth of the result is the model's min-max disparity.
    with torch.no_grad():
        pred = model(**processor(images=rgb, return_tensors="pt")).predicted_depth[:, None]
    pred = torch.nn.functional.interpolate(pred, size=(40, 60), mode="bicubic", align_corners=False)[0, 0].numpy()
    expected = (pred - pred.min()) / (pred.max() - pred.min())
    assert np.allclose(cues.normalized_depth(depth), expected, atol=1e-4)
    # The cues accept it directly.
    stack = cues.dfi(depth)
    assert stack.shape == (40, 60, 3) and np.isfinite(stack).all()
    # Deterministic.
    assert np.array_equal(provider.estimate(rgb), depth)


def test_transformers_depth_metric_passthrough(tiny_depth_model):
    folder, _, _ = tiny_depth_model
    provider = cues.TransformersDepth(folder, metric=True, local_files_only=True)
    depth = provider.estimate(_rgb(32, 32, 1))
    assert provider.metric and depth.shape == (32, 32)
    with pytest.raises(SafelandError, match="uint8"):
        provider.estimate(np.zeros((8, 8), np.uint8))


def test_transformers_depth_bad_folder(tmp_path):
    pytest.importorskip("transformers")
    with pytest.raises(SafelandError, match="cannot load"):
        cues.TransformersDepth(tmp_path, local_files_only=True)


def test_missing_transformers_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "transformers", None)  # makes `import transformers` fail
    with pytest.raises(SafelandError, match=r"safeland\[depth\]"):
        cues.TransformersDepth(tmp_path)


def test_cli_cues_with_depth_model(tiny_depth_model, tmp_path):
    folder, _, _ = tiny_depth_model
    Image.fromarray(_rgb(48, 48, 2)).save(tmp_path / "photo.png")
    out = tmp_path / "out"
    assert main(["cues", str(tmp_path / "photo.png"), "--out", str(out), "--depth-model", str(folder)]) == 0
    assert np.array(Image.open(out / "photo_dfi.png")).shape == (48, 48, 3)


def test_file_depth_looks_up_by_stem(tmp_path):
    disp = np.full((6, 8), 16.0, np.float16)  # 512 / 16 = 32 m
    (tmp_path / "disparity").mkdir()
    Image.fromarray(disp.view(np.uint16)).save(tmp_path / "disparity" / "img_01.png")
    provider = cues.FileDepth(tmp_path / "disparity", fmt="midair")
    depth = provider.estimate(np.zeros((6, 8, 3), np.uint8), source="images/img_01.jpeg")
    assert provider.metric and np.allclose(depth, 32.0)
    # Resized (nearest) to the image when sizes differ.
    assert provider.estimate(np.zeros((12, 16, 3), np.uint8), source="img_01.jpg").shape == (12, 16)
    with pytest.raises(SafelandError, match="source"):
        provider.estimate(np.zeros((6, 8, 3), np.uint8))
    with pytest.raises(SafelandError, match="no such"):
        provider.estimate(np.zeros((6, 8, 3), np.uint8), source="other.jpg")
    with pytest.raises(SafelandError, match="not found"):
        cues.FileDepth(tmp_path / "nope")


def test_file_depth_on_midair(midair_root):
    provider = cues.FileDepth(midair_root / "disparity", fmt="midair")
    image = midair_root / "images" / "cloudy_3001_000004.jpeg"
    rgb = np.array(Image.open(image).convert("RGB"))
    depth = provider.estimate(rgb, source=image)
    assert depth.shape == rgb.shape[:2]
    assert 10 < float(np.nanmedian(depth[depth < 1000])) < 500
