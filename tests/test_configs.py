"""Every config shipped in configs/ loads with the code of this checkout (a renamed or removed key fails)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("forecast*.yaml")), ids=lambda p: p.name)
def test_forecast_configs_load(path):
    from safeland.forecast.seq2seq import build_model
    from safeland.train import load_config

    cfg = load_config(path)  # the one loader: the config's task picks the forecaster's defaults and checks
    assert cfg["task"] == "forecast"
    build_model(cfg["model"])  # the model section builds a network
    assert cfg["data"]


@pytest.mark.parametrize("path", sorted(p for p in CONFIGS.glob("*.yaml") if not p.name.startswith("forecast")),
                         ids=lambda p: p.name)
def test_training_configs_load(path):
    from safeland.models import create_model
    from safeland.train import load_config

    cfg = load_config(path)
    assert cfg["data"]["train"] and cfg["model"]["name"]
    kwargs = cfg["model"].get("kwargs", {})
    if any(str(v).startswith("smp:") for v in kwargs.values()) and importlib.util.find_spec(
            "segmentation_models_pytorch") is None:
        pytest.skip("an smp encoder: built by tests/test_smp.py where the smp extra is installed")
    create_model(cfg["model"]["name"], **{**kwargs, "pretrained": False})
