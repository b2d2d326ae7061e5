#!/usr/bin/env bash
# Test the extras that need torchvision in their own environment, .venv-smp: `smp` (segmentation-models-pytorch
# encoders) and `yolo` (a user's own ultralytics weights as detector).
# smp needs torchvision; PyPI's torchvision does not import beside the CPU torch of .venv, and the pair that
# does work together (torch 2.14.1 + torchvision 0.29.1) is a ~6 GB CUDA build, so it stays out of the main
# environment. SAFELAND_REQUIRE_SMP=1 makes a missing package fail these tests instead of skipping them.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv-smp
. .venv-smp/bin/activate
python -m pip install -q --upgrade pip
python -c "import torchvision" 2>/dev/null || python -m pip install -q "torch==2.14.1" "torchvision==0.29.1"
python -m pip install -q -e ".[smp,yolo,detect,onnx,test]"
SAFELAND_REQUIRE_SMP=1 YOLO_OFFLINE=1 python -m pytest -q tests/test_smp.py tests/test_yolo.py "$@"
