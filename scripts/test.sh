#!/usr/bin/env bash
# Create .venv (if missing), install safeland with every extra that the tests cover, run the tests; then the
# `smp` extra's tests in their own .venv-smp (scripts/test_smp.sh; SAFELAND_TEST_SMP=0 leaves them out).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
# The CPU build of torch first, so that no larger CUDA build is pulled in as a dependency.
python -c "import torch" 2>/dev/null || python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[all]"
python -m pytest -q "$@"
deactivate
if [ "${SAFELAND_TEST_SMP:-1}" != 0 ]; then
    bash scripts/test_smp.sh
fi
