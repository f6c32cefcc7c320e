#!/usr/bin/env bash
# Install diffsim-guide into .venv at the exact versions of requirements.lock, again whenever the lock,
# the pyproject or the extras asked for changed since the last install (their sha256 is kept in
# .venv/diffsim-guide.lock-sha256), and not otherwise. Used by scripts/main.sh and .ci/run.
# Usage: bash scripts/install.sh [EXTRAS]     (EXTRAS: e.g. "test,mjx,video"; default "test")
set -euo pipefail
cd "$(dirname "$0")/.."
extras=${1:-test}
[ -x .venv/bin/python ] || python3 -m venv .venv
source .venv/bin/activate
want=$( { cat requirements.lock pyproject.toml; echo "extras=$extras"; } | sha256sum | cut -d' ' -f1)
stamp=.venv/diffsim-guide.lock-sha256
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && python -c "import diffsim_guide, robosuite" 2>/dev/null; then
  exit 0  # installed from this very lock
fi
pip install -q --upgrade pip
# torch's CPU build: a local wheel where the machine has one, else PyTorch's CPU index (PyPI's Linux
# wheel would pull the multi-GB CUDA build)
pip install -q "torch==2.13.0+cpu" 2>/dev/null \
  || pip install -q torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
pip install -q -c requirements.lock -e ".[$extras]"
echo "$want" > "$stamp"
