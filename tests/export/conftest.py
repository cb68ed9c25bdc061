"""A tiny training workdir with one checkpoint, exported once through the command line."""

from types import SimpleNamespace

import jax.numpy as jnp
import pytest

from lcpr_jax.export.__main__ import main
from lcpr_jax.models import build_model
from lcpr_jax.runs.checkpoints import Checkpoints
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train.state import create_train_state, make_optimizer
from tests.export.frames import config_for, variables_for

STEP = 7


def write_run(workdir, config, variables, step=STEP):
    """A workdir as training leaves it: config.json and a best + latest checkpoint."""
    write_config(workdir, config)
    model = build_model(config.model)
    state = create_train_state(model, variables, make_optimizer(config.train, 10))
    state = state.replace(step=jnp.int32(step))
    ckpts = Checkpoints(workdir, config)
    ckpts.save(step, state, {"data": {"epoch": 0, "batch": step}}, best=True)
    ckpts.close()


@pytest.fixture(scope="session")
def tiny_export(tmp_path_factory):
    """SimpleNamespace(config, variables, workdir, out) of the tiny LCPR model, exported."""
    config = config_for("tiny")
    variables = variables_for(config)
    workdir = tmp_path_factory.mktemp("tiny_run")
    write_run(workdir, config, variables)
    out = workdir / "export"
    assert main(["--workdir", str(workdir), "--out", str(out)]) == 0
    return SimpleNamespace(config=config, variables=variables, workdir=workdir, out=out)
