"""The `smp` extra: segmentation-models-pytorch encoders (the thesis' MobileNetV2 of Ch. 3, EfficientNet-B2 of
Ch. 5) inside every safeland model, through training, checkpoints, ImageNet weights from the hub cache and
ONNX export.

These need torchvision, which the default test environment does not have (see docs/install.md), so here they
skip; `scripts/test_smp.sh` (run by `scripts/test.sh`) installs the extra in `.venv-smp` and sets
SAFELAND_REQUIRE_SMP=1, which turns a missing extra into a failure instead of a skip.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
import yaml

REQUIRED = os.environ.get("SAFELAND_REQUIRE_SMP") == "1"


def _need(module: str):
    """Import `module`; where SAFELAND_REQUIRE_SMP=1 its absence fails the run, elsewhere it skips."""
    if REQUIRED:
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=f"{module} is not installed; scripts/test_smp.sh runs these tests")


smp = _need("segmentation_models_pytorch")

from safeland.errors import SafelandError  # noqa: E402
from safeland.models.onnx import export_onnx  # noqa: E402
from safeland.models import create_loss, create_model, load_model, save_checkpoint  # noqa: E402
from safeland.training.config import load_config  # noqa: E402
from safeland.training.train import train  # noqa: E402
from test_train import make_folder_dataset, tiny_config  # noqa: E402

H, W = 64, 96
# (model, constructor arguments, (output key, channels)) for the three architectures with the thesis' smp encoders
CASES = {
    "or-slznet rgb, MobileNetV2": ("or-slznet", dict(mode="rgb", rgb_encoder="smp:mobilenet_v2"), ("logits", 4)),
    "or-slznet fusion, MobileNetV2": ("or-slznet", dict(mode="fusion", rgb_encoder="smp:mobilenet_v2"),
                                      ("logits", 4)),
    "slz-regression, MobileNetV2": ("slz-regression", dict(encoder="smp:mobilenet_v2"), ("score", 1)),
    "seg-slznet fusion, EfficientNet-B2": ("seg-slznet", dict(mode="fusion", encoder="smp:efficientnet-b2"),
                                           ("logits", 5)),
}


def _inputs(mode: str):
    g = torch.Generator().manual_seed(1)
    image = torch.rand(2, 3, H, W, generator=g)
    return (image,) if mode == "rgb" else (image, torch.rand(2, 3, H, W, generator=g))


def _targets():
    g = torch.Generator().manual_seed(2)
    ranks = torch.randint(0, 5, (2, H, W), generator=g)
    return {"ranks": ranks, "scores": ranks.float() / 4, "valid": torch.ones_like(ranks, dtype=torch.bool)}


@pytest.mark.parametrize("case", list(CASES))
def test_smp_encoder_trains_in_every_model(case):
    name, kwargs, (key, channels) = CASES[case]
    torch.manual_seed(0)
    model = create_model(name, pretrained=False, **kwargs)
    assert model.spec["kwargs"]["pretrained"] is False
    inputs = _inputs(kwargs.get("mode", "rgb"))
    out = model(*inputs)
    assert out[key].shape == (2, channels, H, W)

    loss_fn = create_loss(model.output_kind)
    encoder = model.encoder if name == "slz-regression" else model.rgb_encoder
    before = [p.detach().clone() for p in encoder.parameters()]
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(3):
        opt.zero_grad()
        loss, _ = loss_fn(model(*inputs), _targets())
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0]
    moved = any(not torch.equal(b, p) for b, p in zip(before, encoder.parameters()))
    # SEG-SLZNet's encoders are frozen (Ch. 4.2.6); the others train theirs
    assert moved is (name != "seg-slznet")


def test_smp_checkpoint_rebuilds_without_the_hub(tmp_path, monkeypatch):
    torch.manual_seed(0)
    model = create_model("or-slznet", mode="rgb", rgb_encoder="smp:mobilenet_v2", pretrained=False).eval()
    path = save_checkpoint(tmp_path / "m.pt", model)

    def no_hub(*args, **kwargs):
        raise AssertionError("a checkpoint must rebuild without fetching anything")

    monkeypatch.setattr(smp.encoders, "hf_hub_download", no_hub)
    loaded = load_model(path)
    x = _inputs("rgb")[0]
    with torch.no_grad():
        assert torch.equal(loaded(x)["logits"], model(x)["logits"])
    assert loaded.normalization == model.normalization


_BUILD_PRETRAINED = textwrap.dedent("""
    import json, sys, torch
    from safeland.errors import SafelandError
    from safeland.models import create_model
    try:
        m = create_model("or-slznet", mode="rgb", rgb_encoder="smp:mobilenet_v2", pretrained=True)
    except SafelandError as exc:
        print(json.dumps({"error": str(exc)}))
        sys.exit(0)
    torch.save(m.rgb_encoder.encoder.state_dict(), sys.argv[1])
    print(json.dumps({"normalization": m.normalization["image"]}))
""")


def _build_pretrained_offline(cache, out_file):
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_HUB_CACHE=str(cache), HF_HOME=str(cache.parent / "hf_home"))
    run = subprocess.run([sys.executable, "-c", _BUILD_PRETRAINED, str(out_file)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_smp_imagenet_weights_come_from_the_hub_cache(tmp_path):
    """pretrained=True takes smp's weights from a Hugging Face cache copied from a machine with network
    (here, one written by the test at smp's pinned revision) and fails in one sentence without it."""
    from safetensors.torch import save_file

    cache = tmp_path / "hub"
    missing = _build_pretrained_offline(cache, tmp_path / "none.pt")
    assert "HF_HUB_OFFLINE" in missing["error"] and "pretrained=False" in missing["error"]

    settings = smp.encoders.encoders["mobilenet_v2"]["pretrained_settings"]["imagenet"]
    snapshot = cache / ("models--" + settings["repo_id"].replace("/", "--")) / "snapshots" / settings["revision"]
    snapshot.mkdir(parents=True)
    torch.manual_seed(7)
    weights = smp.encoders.get_encoder("mobilenet_v2", weights=None).state_dict()
    save_file({k: v.contiguous() for k, v in weights.items()}, str(snapshot / "model.safetensors"))
    stats = {"mean": [0.4, 0.45, 0.5], "std": [0.2, 0.25, 0.3]}
    (snapshot / "config.json").write_text(json.dumps(stats))

    got = _build_pretrained_offline(cache, tmp_path / "loaded.pt")
    assert got["normalization"] == stats  # the weights' own normalisation, not the ImageNet default
    loaded = torch.load(tmp_path / "loaded.pt", weights_only=True)
    assert loaded.keys() == weights.keys()
    assert all(torch.equal(loaded[k], weights[k]) for k in weights)


def test_smp_unknown_encoder_is_one_clear_error():
    with pytest.raises(SafelandError, match="smp:no_such_net"):
        create_model("or-slznet", mode="rgb", rgb_encoder="smp:no_such_net", pretrained=False)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("case", ["or-slznet fusion, MobileNetV2", "seg-slznet fusion, EfficientNet-B2"])
def test_smp_models_export_to_onnx_with_parity(case, tmp_path):
    _need("onnxruntime")
    name, kwargs, _ = CASES[case]
    torch.manual_seed(0)
    model = create_model(name, pretrained=False, **kwargs)
    model.train()
    with torch.no_grad():  # non-trivial BatchNorm statistics, so a wrong train/eval mode would show
        model(*_inputs(kwargs["mode"]))
    report = export_onnx(model.eval(), tmp_path / "m.onnx")
    assert report["ok"] and report["rank_mismatch"] == 0 and report["max_score_diff"] <= 1e-4
    assert (tmp_path / "m.onnx").stat().st_size > 1e6


def test_smp_encoder_through_safeland_train(tmp_path):
    data_root = make_folder_dataset(tmp_path / "data")
    cfg = tiny_config(data_root, tmp_path / "run", epochs=2)
    cfg["model"]["kwargs"] = dict(mode="rgb", rgb_encoder="smp:mobilenet_v2", pretrained=False,
                                  decoder_channels=(32, 16, 8), head_stride=8)
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    summary = train(load_config(tmp_path / "c.yaml"), quiet=True)
    assert len(summary["history"]) == 2
    model = load_model(tmp_path / "run" / "best.pt")
    assert model.spec["kwargs"]["rgb_encoder"] == "smp:mobilenet_v2"
    with torch.no_grad():
        logits = model(torch.rand(1, 3, 64, 64))["logits"]
    assert np.isfinite(logits.numpy()).all()


def test_thesis_ch3_config_trains_on_real_data(tmp_path, shared_data):
    """configs/thesis_ch3_regression_mobilenetv2.yaml (Ch. 3: MobileNetV2 U-Net regression) builds and takes
    real training steps on the shared Semantic Drone and Mid-Air samples (random init: the ImageNet weights
    are not on this machine)."""
    from pathlib import Path

    config = Path(__file__).resolve().parents[1] / "configs" / "thesis_ch3_regression_mobilenetv2.yaml"
    cfg = load_config(config, [f"out_dir={tmp_path / 'run'}", f"data.root={shared_data}", "model.kwargs.pretrained=false",
                               "train.epochs=1", "train.steps_per_epoch=2", "train.batch_size=2", "data.crop_px=96",
                               "data.resize_short_px=128", "val.max_images=2"])
    assert cfg["model"]["kwargs"]["encoder"] == "smp:mobilenet_v2" and cfg["train"]["optimizer"] == "adam"
    summary = train(cfg, quiet=True)
    assert summary["steps"] == 2 and np.isfinite(summary["history"][0]["train_loss"])
    model = load_model(tmp_path / "run" / "best.pt")
    assert model.output_kind == "score" and model.spec["kwargs"]["encoder"] == "smp:mobilenet_v2"
