"""A tiny training workdir with one checkpoint, exported once through the command line."""

import json
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.export.__main__ import main
from lcpr_jax.models import build_model
from lcpr_jax.retrieval.whitening import fit_whitening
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


def write_evaluated_run(workdir, config, variables):
    """A run as evaluate.py leaves it for checkpoint best: results.json with 3 point draws,
    equal branch weights (the run trained with the paper's), a raw and a whitened
    threshold, and its whitening.npz (fitted on random descriptors)."""
    write_run(workdir, config, variables)
    (workdir / "eval").mkdir()
    fit_whitening(np.random.default_rng(0).normal(size=(200, 96)), -0.5).save(
        workdir / "eval" / "whitening.npz"
    )
    rows = {"LCPR": 0.7, "LCPR + whitening": 0.9}
    results = {
        "checkpoint": "best",
        "point_draws": 3,
        "branch_weighting": "equal",
        "primary": "LCPR",
        "methods": {row: {"02": {"threshold_at_max_f1": t}} for row, t in rows.items()},
        "whitening": {"file": "whitening.npz", "power": -0.5},
    }
    (workdir / "eval" / "results.json").write_text(json.dumps(results))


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


@pytest.fixture(scope="session")
def evaluated_run(tmp_path_factory):
    """A workdir of the tiny LCPR model as write_evaluated_run leaves it (copy it to change
    it: it is shared)."""
    config = config_for("tiny")
    workdir = tmp_path_factory.mktemp("evaluated") / "run"
    write_evaluated_run(workdir, config, variables_for(config))
    return workdir
