"""Bad configs and checkpoints through the command line: `train.py` and `evaluate.py` end in
one `error:` sentence and a non-zero exit, never a traceback, and leave the last good
checkpoint byte for byte as it was. The loop detector refuses the same checkpoints."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import pytest

from lcpr_jax.command_line import config_file_first
from lcpr_jax.errors import CheckpointError
from lcpr_jax.evaluation.loop_detector import LoopDetector
from lcpr_jax.models import build_model
from lcpr_jax.runs.checkpoints import Checkpoints
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train.state import create_train_state, init_variables, make_optimizer
from tests.data.fixtures import write_kitti_sequence
from tests.train.tiny_data import tiny_config

REPO = Path(__file__).resolve().parents[1]
TINY = str(REPO / "configs" / "default.py") + ":tiny"


def _run(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    return subprocess.run(
        [sys.executable, str(REPO / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _one_sentence(result, *words: str) -> str:
    """The single `error:` line of a failed run; asserts no traceback and the words."""
    assert result.returncode != 0, result.stdout[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-4000:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, result.stderr[-4000:]
    for word in words:
        assert word in errors[0], errors[0]
    return errors[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _config(root: Path):
    config = tiny_config(max_steps=2)
    config.data.format = "kitti"
    config.data.root = str(root)
    config.data.cache_dir = str(root / "cache")
    config.data.train_sequences = ("00",)
    config.data.val_sequences = ("00",)
    config.eval.sequences = ("00",)
    return config


class _Toy(nn.Module):
    """Another model: its checkpoint restores, but its parameters are not LCPR's."""

    @nn.compact
    def __call__(self, x, train=False):
        return nn.Dense(3)(x)


def _save_run(workdir: Path, config, model=None, steps=(1, 2)) -> None:
    """A workdir as train.py leaves it: config.json and checkpoints 1 and 2 of `model`
    (default: the config's, with zero weights shaped by tracing, so nothing compiles)."""
    if model is None:
        model = build_model(config.model)
        shapes = jax.eval_shape(
            lambda: init_variables(
                model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
            )
        )
        variables = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    else:
        variables = model.init(jax.random.PRNGKey(0), jnp.ones((1, 4)))
    state = create_train_state(model, variables, make_optimizer(config.train, 10))
    write_config(workdir, config)
    ckpts = Checkpoints(workdir, config)
    for step in steps:
        meta = {"data": {"epoch": 0, "batch": step}, "rng": [0, step], "best_max_f1": 0.1}
        ckpts.save(step, state.replace(step=jnp.int32(step)), meta, best=True)
    ckpts.close()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{"data": a KITTI-layout root, "good": a saved run, "other": one of another model}."""
    root = tmp_path_factory.mktemp("cli")
    write_kitti_sequence(root / "data", "00", num_frames=40, image_hw=(24, 32))
    _save_run(root / "good", _config(root / "data"))
    _save_run(root / "other", _config(root / "data"), model=_Toy())
    return root


@pytest.fixture
def good(runs, tmp_path):
    """A fresh copy of the good run (each test may damage it)."""
    shutil.copytree(runs / "good", tmp_path / "run")
    return tmp_path / "run"


OVERRIDES = {
    "wrong type": (["--config.train.max_steps=abc"], ["--config.train.max_steps=abc"]),
    "wrong tuple": (["--config.data.image_size=abc"], ["--config.data.image_size=abc"]),
    "unknown key": (["--config.train.nosuchkey=1"], ["'nosuchkey'"]),
    # ml_collections words a near miss otherwise (a suggestion inside the key's quotes).
    "misspelt key": (["--config.train.max_stpes=3"], ["did you mean --config.train.max_steps"]),
    "misspelt section": (["--config.tran.max_steps=3"], ["'tran'", "--config.train?"]),
    "unknown variant": ([], ["nosuchvariant"]),
    # A value out of its range: before the checkpoint is read or a frame embedded.
    "out of range": (["--config.eval.min_gap=-5"], ["eval.min_gap=-5: expected 0 or more"]),
}


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
@pytest.mark.parametrize("case", sorted(OVERRIDES))
def test_bad_override_is_one_sentence(tmp_path, good, script, case):
    args, words = OVERRIDES[case]
    spec = TINY.replace(":tiny", ":nosuchvariant") if case == "unknown variant" else TINY
    before = _snapshot(good)
    result = _run(script, f"--config={spec}", f"--workdir={good}", *args, cwd=tmp_path)
    _one_sentence(result, *words)
    assert _snapshot(good) == before


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_without_config_a_bad_key_or_argument_is_one_sentence(tmp_path, script):
    """Without --config, config_flags applies the overrides while the flag is defined, at
    import (a traceback before); a positional argument was absl's usage text and exit 1."""
    workdir = tmp_path / "run"
    result = _run(script, f"--workdir={workdir}", "--config.data.d_poss=1", cwd=REPO)
    assert result.returncode == 2
    _one_sentence(result, "--config.data.d_poss=1", "did you mean --config.data.d_pos?")
    result = _run(script, f"--workdir={workdir}", "extra", cwd=REPO)
    assert result.returncode == 2
    _one_sentence(result, "unexpected arguments ['extra']")
    assert not workdir.exists()


def test_config_file_first_moves_only_the_file():
    argv = ["--config.seed=1", "--workdir=w", "--config", "c.py:tiny", "--config.a=2"]
    assert config_file_first(argv) == [
        "--config",
        "c.py:tiny",
        "--config.seed=1",
        "--workdir=w",
        "--config.a=2",
    ]
    assert config_file_first(["--config.seed=1", "--config=c.py"]) == [
        "--config=c.py",
        "--config.seed=1",
    ]
    assert config_file_first(["--config.seed=1", "--config"]) == ["--config.seed=1", "--config"]


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_an_override_before_config_applies(tmp_path, good, script):
    """config_flags refused `--config.K=V --config F` ("Found ... before a value for
    --config"); the override now applies: its range check is the sentence."""
    result = _run(
        script, "--config.eval.min_gap=-5", "--config", TINY, f"--workdir={good}", cwd=tmp_path
    )
    _one_sentence(result, "eval.min_gap=-5: expected 0 or more")


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_config_file_with_a_syntax_error(tmp_path, good, script):
    bad = tmp_path / "broken.py"
    bad.write_text("def get_config(:\n    pass\n")
    result = _run(script, f"--config={bad}", f"--workdir={good}", cwd=tmp_path)
    _one_sentence(result, "broken.py", "syntax error at line 1")
    missing = _run(script, f"--config={tmp_path / 'none.py'}", f"--workdir={good}", cwd=tmp_path)
    _one_sentence(missing, "none.py", "not found")
    plain = tmp_path / "plain.py"
    plain.write_text("x = 1\n")
    result = _run(script, f"--config={plain}", f"--workdir={good}", cwd=tmp_path)
    _one_sentence(result, "plain.py", "has no get_config(variant) function")


def _truncate_latest(run: Path) -> Path:
    """Truncates every file of the newest step's variables; returns that step folder."""
    step = run / "checkpoints" / "2"
    for f in (step / "variables").rglob("*"):
        if f.is_file() and f.stat().st_size:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return step


def test_truncated_checkpoint(tmp_path, good):
    _truncate_latest(good)
    kept = _snapshot(good / "checkpoints" / "1")
    result = _run("evaluate.py", f"--workdir={good}", "--checkpoint=latest", cwd=tmp_path)
    _one_sentence(result, "checkpoints/2", "cannot be restored")
    with pytest.raises(CheckpointError, match="checkpoints/2: cannot be restored"):
        LoopDetector.from_checkpoint(good, "latest")
    assert _snapshot(good / "checkpoints" / "1") == kept


@pytest.mark.slow  # train.py prepares the data and compiles the model before it restores
def test_train_resuming_a_truncated_checkpoint(tmp_path, runs, good):
    _truncate_latest(good)
    kept = _snapshot(good / "checkpoints" / "1")
    config_file = tmp_path / "run_config.py"
    config_file.write_text(
        "from pathlib import Path\n"
        "from tests.test_cli_errors import _config\n\n\n"
        "def get_config(variant=''):\n"
        f"    return _config(Path({str(runs / 'data')!r}))\n"
    )
    result = _run("train.py", f"--config={config_file}", f"--workdir={good}", cwd=tmp_path)
    _one_sentence(result, "checkpoints/2")
    assert _snapshot(good / "checkpoints" / "1") == kept


def test_checkpoint_of_another_model(tmp_path, runs, good):
    # The other run's step folder copied over this run's newest one.
    shutil.rmtree(good / "checkpoints" / "2")
    shutil.copytree(runs / "other" / "checkpoints" / "2", good / "checkpoints" / "2")
    kept = _snapshot(good / "checkpoints" / "1")
    result = _run("evaluate.py", f"--workdir={good}", "--checkpoint=latest", cwd=tmp_path)
    _one_sentence(result, "another model's parameters")
    with pytest.raises(CheckpointError, match="another model's parameters"):
        LoopDetector.from_checkpoint(good, "latest")
    assert _snapshot(good / "checkpoints" / "1") == kept

    # train.py on a workdir of another model's config: refused before any data is read.
    before = _snapshot(good)
    other = _run(
        "train.py", f"--config={TINY}", "--config.model.vlad_output_dim=16", f"--workdir={good}",
        cwd=tmp_path,
    )  # fmt: skip
    _one_sentence(other, "model.vlad_output_dim")
    assert _snapshot(good) == before
