"""Weight averaging of a run's checkpoints: the mean it writes, the run folder it makes, and
its one-sentence errors."""

import json

import jax
import numpy as np
import pytest

from lcpr_jax.errors import CheckpointError, ConfigError
from lcpr_jax.runs import average
from lcpr_jax.runs.checkpoints import load_variables
from tests.runs.test_checkpoints import _saved_run
from tests.train.tiny_data import tiny_config


def test_average_of_the_last_checkpoints_is_their_mean(tmp_path):
    run, out = tmp_path / "run", tmp_path / "avg"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2, 3))
    # Each saved step adds 1.0 to every parameter: the mean of steps 2 and 3 is step 2 + 0.5.
    assert average.main(["--workdir", str(run), "--out", str(out), "--last", "2"]) == 0
    config, mean = load_variables(out, "best")
    _, step2 = load_variables(run, str(run / "checkpoints" / "2"))
    jax.tree.map(
        lambda m, s: np.testing.assert_allclose(m, np.asarray(s) + 0.5, rtol=1e-6),
        mean["params"],
        step2["params"],
    )
    # BatchNorm statistics are averaged too (all steps share them here).
    jax.tree.map(np.testing.assert_array_equal, mean["batch_stats"], step2["batch_stats"])
    assert "weights of steps 2+3 averaged" in config.variant
    assert json.loads((out / "average.json").read_text())["averaged_steps"] == [2, 3]
    assert sorted(p.name for p in (out / "best").iterdir()) == ["3"]


def test_errors_name_the_step_or_folder(tmp_path, capsys):
    run = tmp_path / "run"
    _saved_run(run, tiny_config(keep_checkpoints=3), steps=(1, 2))
    with pytest.raises(CheckpointError, match="no step 5; kept steps: 1, 2"):
        average.average_run(run, tmp_path / "avg", steps=[1, 5])
    with pytest.raises(ConfigError, match="must not be the run averaged"):
        average.average_run(run, run)
    assert average.main(["--workdir", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    assert (
        capsys.readouterr()
        .err.strip()
        .endswith("no checkpoints folder; train first or check --workdir")
    )
    with pytest.raises(CheckpointError, match="different variables"):
        average.average_variables([{"a": np.ones(2)}, {"b": np.ones(2)}])
