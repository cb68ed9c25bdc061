"""The package's layers (pyproject.toml [tool.importlinter], README "Layout") hold: no module
imports from a layer above its own, function-local imports included."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """`lint-imports` on the package under `root`, with `root`'s pyproject.toml contract."""
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        found = shutil.which("lint-imports")
        if found is None:  # import-linter is a test dependency (pyproject.toml [test])
            pytest.fail("lint-imports not found: pip install -e '.[test]' installs import-linter")
        exe = Path(found)
    return subprocess.run(
        [str(exe), "--no-cache", "--no-logo"],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": ""},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_layers_contract_is_kept():
    result = _lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Contracts: 1 kept, 0 broken." in result.stdout
    # No import is exempted from the contract.
    assert "ignore_imports" not in (ROOT / "pyproject.toml").read_text()


def test_an_upward_function_local_import_breaks_the_contract(tmp_path):
    """The check would catch a range projection that reached up into the models."""
    shutil.copytree(
        ROOT / "lcpr_jax", tmp_path / "lcpr_jax", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    op = tmp_path / "lcpr_jax" / "ops" / "range_image.py"
    op.write_text(
        op.read_text() + "\n\ndef _upward():\n    from lcpr_jax.models import build_model\n\n"
        "    return build_model\n"
    )
    result = _lint_imports(tmp_path)
    assert result.returncode != 0
    assert "lcpr_jax.ops.range_image -> lcpr_jax.models" in result.stdout, result.stdout
