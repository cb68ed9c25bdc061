#!/usr/bin/env bash
# The device check in two steps (bench/device_check.py's docstring says what it measures).
#   bash bench/device_check.sh prepare   # on a CPU machine with the project's .venv (Open3D):
#                                        # data/device_check/world (KITTI layout, ~25 MB) and
#                                        # data/device_check/wheels (ml-collections), ~10 s
#   bash bench/device_check.sh run       # on the GPU machine, with data/device_check carried:
#                                        # installs --no-deps offline, writes $OUT/device_check.*
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=data/device_check

case "${1:-}" in
prepare)
    PY=${PYTHON:-.venv/bin/python}
    rm -rf "$DEST/world"
    # Paper-size inputs are 96x320 images and 8192 points; 32 beams x 512 columns give ~14k.
    PYTHONPATH=$PWD "$PY" -m lcpr_jax.data.synthetic --preset urban-loop --out "$DEST/world" \
        --frames 80 --beams 32 --azimuth-steps 512 --image-size 96x320 --no-progress
    "$PY" -m pip download --quiet --no-deps -d "$DEST/wheels" "ml-collections>=1.1"
    du -sh "$DEST"
    ;;
run)
    PY=${PYTHON:-python3}
    OUT_DIR=${OUT:-runs/device_check}
    mkdir -p "$OUT_DIR"
    export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
    # The GPU machine has no network and no ml-collections (a small pure-Python wheel).
    "$PY" -c "import ml_collections" 2>/dev/null ||
        "$PY" -m pip install --quiet --no-deps --no-index "$DEST"/wheels/*.whl
    # The project itself, without touching the machine's jax/torch; PYTHONPATH is the fallback.
    "$PY" -m pip install --quiet --no-deps --no-index --no-build-isolation -e . \
        >"$OUT_DIR/pip_install.log" 2>&1 || echo "pip install -e . failed (see pip_install.log); using PYTHONPATH"
    { nvidia-smi -L || true; "$PY" -c "import jax; print(jax.__version__, jax.devices())"; } 2>&1 |
        tee "$OUT_DIR/devices.txt"
    "$PY" bench/device_check.py --data "$DEST/world" --out "$OUT_DIR/device_check.json" \
        --workdir "${TMPDIR:-/tmp}/device_check" "${@:2}" 2>&1 | tee "$OUT_DIR/device_check.log"
    ;;
*)
    echo "usage: bash bench/device_check.sh prepare|run [device_check.py flags]" >&2
    exit 2
    ;;
esac
