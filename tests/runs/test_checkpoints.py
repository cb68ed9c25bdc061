"""Checkpoint save/restore round trip, and one-sentence errors for bad checkpoint folders."""

import json

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.errors import CheckpointError
from lcpr_jax.runs.checkpoints import Checkpoints, load_variables
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train.state import create_train_state, make_optimizer
from tests.train.tiny_data import tiny_config


class _Toy(nn.Module):
    @nn.compact
    def __call__(self, x, train=False):
        return nn.BatchNorm(use_running_average=not train)(nn.Dense(3)(x))


def _state(config, seed=0):
    model = _Toy()
    variables = model.init(jax.random.PRNGKey(seed), jnp.ones((2, 4)))
    return create_train_state(model, variables, make_optimizer(config.train, 10))


def _saved_run(tmp_path, config, steps=(1, 2, 3)):
    write_config(tmp_path, config)
    ckpts = Checkpoints(tmp_path, config)
    state = _state(config)
    for step in steps:
        state = state.replace(
            step=jnp.int32(step), params=jax.tree.map(lambda x: x + 1.0, state.params)
        )
        ckpts.save(step, state, {"data": {"epoch": 0, "batch": step}}, best=step == 2)
    ckpts.close()
    return state


def test_round_trip_keeps_last_n_and_best(tmp_path):
    config = tiny_config(keep_checkpoints=2)
    saved = _saved_run(tmp_path, config)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["2", "3"]
    ckpts = Checkpoints(tmp_path, config)
    state, meta = ckpts.restore(_state(config, seed=1))
    assert int(state.step) == 3 and meta["data"] == {"epoch": 0, "batch": 3}
    for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(saved.params), strict=True):
        np.testing.assert_array_equal(a, b)
    cfg, best = load_variables(tmp_path, "best")
    _, latest = load_variables(tmp_path, "latest")
    _, by_path = load_variables(tmp_path, str(tmp_path / "checkpoints" / "3"))
    assert cfg.model.token_dim == config.model.token_dim
    assert cfg.data.image_size == tuple(config.data.image_size)
    kernel = lambda v: np.asarray(v["params"]["Dense_0"]["kernel"])  # noqa: E731
    np.testing.assert_array_equal(kernel(latest), kernel(by_path))
    np.testing.assert_allclose(kernel(latest) - kernel(best), 1.0, atol=1e-6)  # best: step 2
    assert "BatchNorm_0" in best["batch_stats"]


def test_fresh_workdir_has_nothing_to_restore(tmp_path):
    config = tiny_config()
    assert Checkpoints(tmp_path, config).restore(_state(config)) == (None, None)


def test_incompatible_config_is_an_error(tmp_path):
    config = tiny_config()
    _saved_run(tmp_path, config)
    other = tiny_config()
    other.model.token_dim = 32
    with pytest.raises(CheckpointError, match=r"model.token_dim=64 but this config has 32"):
        Checkpoints(tmp_path, other).check_compatible()


def test_a_run_saved_before_a_model_key_existed_resumes_with_its_old_meaning(tmp_path):
    old = tiny_config()
    del old.model["branch_weighting"]  # as runs of earlier releases saved their config
    _saved_run(tmp_path, old)
    assert Checkpoints(tmp_path, tiny_config()).check_compatible()["step"] == 3
    other = tiny_config()
    other.model.branch_weighting = "equal"
    with pytest.raises(CheckpointError, match=r"model.branch_weighting='learned' but this"):
        Checkpoints(tmp_path, other).check_compatible()


def test_corrupt_checkpoint_is_an_error(tmp_path):
    config = tiny_config()
    _saved_run(tmp_path, config)
    for f in (tmp_path / "checkpoints" / "3" / "variables").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="checkpoints/3: cannot be restored"):
        Checkpoints(tmp_path, config).restore(_state(config))
    (tmp_path / "checkpoints" / "3" / "meta" / "metadata").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt"):
        Checkpoints(tmp_path, config).restore(_state(config))


def test_damaged_values_are_an_error_naming_the_array_and_the_other_steps(tmp_path):
    """Bytes damaged inside an array file restore without error, as NaN (a bad-input hunt
    found evaluation scoring 0.000 and resuming blaming the learning rate)."""
    config = tiny_config()
    write_config(tmp_path, config)
    ckpts = Checkpoints(tmp_path, config)
    state = _state(config)
    for step in (1, 2):
        kernel = state.params["Dense_0"]["kernel"]
        dense = {**state.params["Dense_0"], "kernel": kernel.at[0, 0].set(jnp.nan)}
        params = {**state.params, "Dense_0": dense}
        broken = state.replace(step=jnp.int32(step), params=params if step == 2 else state.params)
        ckpts.save(step, broken, {"data": {"epoch": 0, "batch": step}}, best=False)
    ckpts.close()
    message = r"checkpoints/2: params/Dense_0/kernel holds NaN or inf .* steps on disk: step 1\)"
    with pytest.raises(CheckpointError, match=message):
        load_variables(tmp_path, "latest")
    with pytest.raises(CheckpointError, match="Dense_0/kernel holds NaN"):
        Checkpoints(tmp_path, config).restore(_state(config))
    assert np.isfinite(
        load_variables(tmp_path, str(tmp_path / "checkpoints" / "1"))[1]["params"]["Dense_0"][
            "kernel"
        ]
    ).all()


def test_foreign_files_and_missing_runs_are_errors(tmp_path):
    config = tiny_config()
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "model.pth").write_text("x")
    with pytest.raises(CheckpointError, match="not Orbax step folders"):
        Checkpoints(tmp_path, config)
    with pytest.raises(CheckpointError, match="no checkpoint found"):
        load_variables(tmp_path / "nothing", "latest")
    with pytest.raises(CheckpointError, match="expected 'best', 'latest' or a step folder"):
        load_variables(tmp_path, "newest")


def test_best_falls_back_to_latest_and_config_is_json(tmp_path, capsys):
    config = tiny_config()
    write_config(tmp_path, config)
    ckpts = Checkpoints(tmp_path, config)
    ckpts.save(5, _state(config), {"data": {}})
    ckpts.close()
    load_variables(tmp_path, "best")
    assert "no best checkpoint" in capsys.readouterr().err
    assert json.loads((tmp_path / "config.json").read_text())["train"]["batch_size"] == 4
