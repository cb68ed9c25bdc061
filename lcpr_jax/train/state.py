"""The train state pytree (params, BatchNorm statistics, optimiser state) and the optimiser."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax.training import train_state

from lcpr_jax.errors import ConfigError
from lcpr_jax.models.inputs import reads_images

OPTIMIZERS = ("sgd", "adam", "adamw")
SCHEDULES = ("constant", "cosine", "warmup_cosine")


class TrainState(train_state.TrainState):
    """flax TrainState plus BatchNorm running statistics; `apply_fn` and `tx` are static."""

    batch_stats: Any = None


def check_optimizer_config(train_config) -> None:
    """ConfigError naming the value when `train`'s optimiser or schedule settings are not
    ones `make_optimizer` can run; needs no data (the total step count may still be
    unknown: `warmup_steps` is checked against it again once the data says)."""
    t = train_config
    lr = float(t.learning_rate)
    if not lr > 0:  # also NaN
        raise ConfigError(f"train.learning_rate={lr}: expected a positive learning rate")
    wd = float(t.weight_decay)
    if not wd >= 0:
        raise ConfigError(f"train.weight_decay={wd}: expected 0 (off) or more")
    momentum = float(t.momentum)
    if t.optimizer == "sgd" and not 0 <= momentum < 1:
        raise ConfigError(f"train.momentum={momentum}: expected a value in [0, 1) for sgd")
    warmup = int(t.get("warmup_steps", 0))
    if warmup < 0:
        raise ConfigError(f"train.warmup_steps={warmup}: expected 0 or more")
    # The optimiser and schedule names, and warmup_steps against max_steps when it is set
    # (else against any count above it: the epochs' step count is not known yet).
    make_optimizer(t, int(t.max_steps) or warmup + 1)


def make_schedule(train_config, total_steps: int) -> optax.Schedule:
    """Learning rate per step from `train.schedule`, `learning_rate`, `warmup_steps`."""
    lr = float(train_config.learning_rate)
    name = train_config.schedule
    total = max(int(total_steps), 1)
    if name == "constant":
        return optax.constant_schedule(lr)
    if name == "cosine":
        return optax.cosine_decay_schedule(lr, decay_steps=total)
    if name == "warmup_cosine":
        warmup = int(train_config.warmup_steps)
        if not 0 <= warmup < total:
            raise ConfigError(
                f"train.warmup_steps={warmup}: expected 0 <= warmup_steps < total steps ({total})"
            )
        return optax.warmup_cosine_decay_schedule(
            0.0, lr, warmup_steps=warmup, decay_steps=total, end_value=0.0
        )
    raise ConfigError(f"train.schedule={name!r}: expected one of {list(SCHEDULES)}")


def make_optimizer(train_config, total_steps: int) -> optax.GradientTransformation:
    """The optimiser of `train.optimizer`.

    sgd follows the paper's PyTorch SGD: weight decay is an L2 term added to the
    gradient before momentum (`torch.optim.SGD(weight_decay=...)`); adam does the
    same (torch Adam); adamw decays the weights decoupled from the gradient.
    """
    schedule = make_schedule(train_config, total_steps)
    wd = float(train_config.weight_decay)
    name = train_config.optimizer
    if name == "sgd":
        momentum = float(train_config.momentum)
        sgd = optax.sgd(schedule, momentum=momentum if momentum > 0 else None)
        return optax.chain(optax.add_decayed_weights(wd), sgd) if wd > 0 else sgd
    if name == "adam":
        adam = optax.adam(schedule)
        return optax.chain(optax.add_decayed_weights(wd), adam) if wd > 0 else adam
    if name == "adamw":
        return optax.adamw(schedule, weight_decay=wd)
    raise ConfigError(f"train.optimizer={name!r}: expected one of {list(OPTIMIZERS)}")


def create_train_state(model, variables: dict, tx: optax.GradientTransformation) -> TrainState:
    """Wraps initialised `variables` ({"params", optional "batch_stats"}) into a TrainState."""
    state = TrainState.create(
        apply_fn=model.apply,
        params=variables["params"],
        batch_stats=variables.get("batch_stats", {}),
        tx=tx,
    )
    # A strongly typed int32 step (TrainState.create uses a Python 0, weakly typed under
    # jit): a state restored from a checkpoint then has the same jit signature as a fresh
    # one, so a resumed run reuses the compiled step instead of compiling it again.
    return state.replace(step=jnp.zeros((), jnp.int32))


def init_variables(model, rng: jax.Array, image_size, num_points: int) -> dict:
    """Initialises the model on a batch of 2 zero frames (2 so BatchNorm sees a batch);
    a model that reads no images (LiDAR-only) gets None, not zeros."""
    height, width = image_size
    images = jnp.zeros((2, height, width, 3), jnp.float32) if reads_images(model) else None
    points = jnp.zeros((2, num_points, 3), jnp.float32)
    # Random points: zeros would make FPS/kNN degenerate but shapes are all init needs.
    points = points + jax.random.normal(rng, points.shape) * 0.1
    variables = jax.jit(lambda r: model.init(r, images, points, train=False))(rng)
    return dict(variables)
