"""Every config shipped in configs/ loads with the code of this checkout (a renamed or removed key fails)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("forecast*.yaml")), ids=lambda p: p.name)
def test_forecast_configs_load(path):
    from safeland.models.seq2seq import build_model
    from safeland.training.config import load_config

    cfg = load_config(path)  # the one loader: the config's task picks the forecaster's defaults and checks
    assert cfg["task"] == "forecast"
    build_model(cfg["model"])  # the model section builds a network
    assert cfg["data"]


@pytest.mark.parametrize("path", sorted(p for p in CONFIGS.glob("*.yaml") if not p.name.startswith("forecast")),
                         ids=lambda p: p.name)
def test_training_configs_load(path):
    from safeland.models import create_model
    from safeland.training.config import load_config

    cfg = load_config(path)
    assert cfg["data"]["train"] and cfg["model"]["name"]
    kwargs = cfg["model"].get("kwargs", {})
    if any(str(v).startswith("smp:") for v in kwargs.values()) and importlib.util.find_spec(
            "segmentation_models_pytorch") is None:
        pytest.skip("an smp encoder: built by tests/test_smp.py where the smp extra is installed")
    create_model(cfg["model"]["name"], **{**kwargs, "pretrained": False})


def test_leave_one_dataset_out_config_never_sees_aeroscapes():
    """configs/lodo_no_aeroscapes.yaml: the landing test's left-out dataset is in neither training nor the
    validation that picks the checkpoint; the recipe is stage 1's (lite0, frozen stem), on one thread."""
    from safeland.training.config import load_config

    cfg = load_config(CONFIGS / "lodo_no_aeroscapes.yaml")
    used = {e["dataset"] for e in cfg["data"]["train"] + cfg["data"]["val"]}
    assert used == {"semantic_drone", "midair"}
    assert cfg["model"]["kwargs"]["rgb_encoder"] == "lite0" and cfg["train"]["threads"] == 1
    assert "rgb_encoder._conv_stem" in cfg["train"]["freeze"] and cfg["out_dir"] == "runs/lodo_no_aeroscapes"
