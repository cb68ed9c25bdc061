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
