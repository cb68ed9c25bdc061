"""Every check of a training config that needs no data, run before any data is generated.

Generating and caching the default synthetic world takes minutes; a config mistake that
only the first training step would meet (a patch size that does not tile the image, a
misspelt optimiser, a negative radius) should cost seconds instead.
"""

from __future__ import annotations

from pathlib import Path

import jax

from lcpr_jax.data.mining import check_mining
from lcpr_jax.data.tuples import check_batch_settings
from lcpr_jax.errors import ConfigError
from lcpr_jax.lr_scales_spec import parse_lr_scales
from lcpr_jax.models import build_model
from lcpr_jax.models.descriptor_branches import descriptor_branches
from lcpr_jax.models.input_fit import check_inputs_fit
from lcpr_jax.retrieval.eval_settings import check_eval_settings
from lcpr_jax.train.devices import driver_kind
from lcpr_jax.train.state import check_optimizer_config
from lcpr_jax.train.steps import check_step_config


def _check_steps(train_config) -> None:
    t = train_config
    if t.batch_size < 1:
        raise ConfigError(f"train.batch_size={t.batch_size}: expected a positive number of tuples")
    if t.batch_size % jax.process_count():
        raise ConfigError(
            f"train.batch_size={t.batch_size} does not divide by {jax.process_count()} processes"
        )
    if t.max_steps < 0 or t.num_epochs < 0 or (t.max_steps == 0 and t.num_epochs == 0):
        raise ConfigError(
            f"train.max_steps={t.max_steps}, train.num_epochs={t.num_epochs}: expected a positive "
            "max_steps or num_epochs"
        )
    for key in ("mining_every", "eval_every", "checkpoint_every"):
        if int(t.get(key, 0)) < 0:
            raise ConfigError(f"train.{key}={t[key]}: expected 0 (once an epoch) or more steps")
    if int(t.keep_checkpoints) < 1:
        raise ConfigError(
            f"train.keep_checkpoints={t.keep_checkpoints}: expected 1 or more (the latest "
            "checkpoint is what a stopped run resumes from)"
        )


def check_init_from(spec) -> None:
    """ConfigError when `train.init_from` names no folder (its checkpoint is read later,
    with the data open, and refused there in one sentence when damaged)."""
    if not isinstance(spec, str):
        raise ConfigError(f"train.init_from={spec!r}: expected the path of a training workdir")
    if spec and not Path(spec).is_dir():
        raise ConfigError(
            f"train.init_from={spec}: no such folder, expected a training workdir (its best "
            "checkpoint) or a step folder such as runs/x/best/200"
        )


def check_before_data(config) -> str:
    """ConfigError (one sentence naming the key) for whatever in `config` would fail once
    training started: steps, optimiser, loss, batches, mining, driver, validation, and
    whether the model's sizes fit `data.image_size` and `data.num_points`. Returns `data.mining`."""
    t = config.train
    _check_steps(t)
    check_optimizer_config(t)
    check_batch_settings(config.data)
    mining = check_mining(config.data)
    check_step_config(config)
    driver_kind(t.driver, int(t.batch_size))
    check_eval_settings(config.eval)  # validation reads the eval section too
    model = build_model(config.model)
    check_inputs_fit(model, config.model, config.data)
    descriptor_branches(config.eval, config.model, model)  # what validation will score
    check_init_from(t.get("init_from", ""))
    parse_lr_scales(t.get("lr_scales", ""))  # its module names once the model is initialised
    return mining
