"""Pure step functions: `train_step(state, batch, rng, *, axis_name=None) -> (state, metrics)`.

With `axis_name` set (under `jax.pmap` or `jax.shard_map`) gradients and metrics are
averaged over that axis and the model's BatchNorm layers use cross-replica statistics,
so a step over the devices' shards equals one step over the global batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from jax import lax

from lcpr_jax.data.range_cache import supplied_extras
from lcpr_jax.errors import ConfigError
from lcpr_jax.losses import get_loss, tuple_distances
from lcpr_jax.models import build_model
from lcpr_jax.models.inputs import check_inputs

# Batch entries that say where the frames are: for the loss, not inputs of the network.
GEOMETRY_KEYS = ("positions", "groups")


def _flatten_frames(batch: dict):
    """`[B, T, ...]` tuples -> `[B*T, ...]` frames, so the network runs once per step:
    (images, points, {"range_images": ...} when the batch has them, else {})."""
    b, t = batch["points"].shape[:2]
    flat = {
        k: v.reshape((b * t,) + v.shape[2:]) for k, v in batch.items() if k not in GEOMETRY_KEYS
    }
    return flat.pop("images", None), flat.pop("points"), flat  # no images: LiDAR-only


def check_model_inputs(config, model=None) -> None:
    """ConfigError when the data supplies inputs (range images when data.range_image asks)
    that the model (default: the config's) does not declare it takes."""
    model = build_model(config.model) if model is None else model
    check_inputs(model, supplied_extras(config.data), config.model.get("name", "lcpr"))


def check_step_config(config):
    """The step's settings after checking them (ConfigError naming the value): the loss
    function, `train.global_margin` and `train.branch_loss_weight`. Needs no data, so
    training runs it before generating any (train/preflight.py)."""
    loss_fn = get_loss(config.train.loss)
    batch_wide = config.train.loss == "batch_hard"
    margin = float(config.train.margin)
    if not margin >= 0:
        raise ConfigError(f"train.margin={margin}: expected a margin of 0 or more")
    global_margin = float(config.train.get("global_margin", 0.0))
    if global_margin < 0 or (global_margin and not batch_wide):
        raise ConfigError(
            f"train.global_margin={global_margin}: expected 0 (off) or, with "
            "train.loss='batch_hard', a positive margin"
        )
    model_config = config.model
    plain_model = build_model(model_config)  # for the checks; the step builds its own
    check_model_inputs(config, plain_model)
    branch_weight = float(config.train.get("branch_loss_weight", 0.0))
    if branch_weight < 0:
        raise ConfigError(f"train.branch_loss_weight={branch_weight}: expected 0 or more")
    if branch_weight and not hasattr(plain_model, "descriptor_and_branches"):
        raise ConfigError(
            f"train.branch_loss_weight={branch_weight}: model.name={model_config.name!r} has no "
            "per-branch descriptors to train (lcpr and late_fusion have); set it to 0"
        )
    return loss_fn, global_margin, branch_weight


def make_train_step(config, schedule: optax.Schedule):
    """Returns `train_step(state, batch, rng, *, axis_name=None) -> (state, metrics)`.

    batch: {"images": float32 `[B, T, H, W, 3]`, "points": float32 `[B, T, P, 3]`, and
    "range_images" float32 `[B, T, H', W']` when data.range_image asks} (per device when
    `axis_name` is set). metrics: float32 scalars `loss`,
    `grad_norm`, `learning_rate`, `active` (fraction of active hinge terms) and
    `finite` (1 when loss and gradients were finite; the state is left unchanged
    otherwise, so a non-finite step can never reach a checkpoint). With
    `train.branch_loss_weight` > 0, `loss` is the fused loss plus that weight times
    each branch's loss, and `loss_<branch>` reports each branch's own loss.
    """
    loss_fn, global_margin, branch_weight = check_step_config(config)
    # batch_hard mines negatives among all tuples of the batch: over devices, the global one.
    batch_wide = config.train.loss == "batch_hard"
    margin = float(config.train.margin)
    d_pos, d_neg = float(config.data.d_pos), float(config.data.d_neg)
    model_config = config.model

    def train_step(state, batch, rng, *, axis_name=None):
        model = build_model(model_config, axis_name=axis_name)
        images, points, extra = _flatten_frames(batch)
        b, t = batch["points"].shape[:2]
        rng = jax.random.fold_in(rng, state.step)
        if axis_name is not None:
            rng = jax.random.fold_in(rng, lax.axis_index(axis_name))

        def gathered(x):
            if axis_name is not None and batch_wide:
                # Negatives from the whole global batch, as on one device. Every device
                # then holds the global loss, and the gather's transpose sums the devices'
                # cotangents, so the pmean of the gradients below is the global gradient.
                x = lax.all_gather(x, axis_name, tiled=True)
            return x

        def tuples(desc):
            return gathered(desc.reshape(b, t, -1))

        geometry = {"global_margin": global_margin} if global_margin else {}
        if batch_wide and "positions" in batch:
            geometry |= dict(
                positions=gathered(batch["positions"]),
                groups=gathered(batch["groups"]),
                d_pos=d_pos,
                d_neg=d_neg,
            )

        def loss_of(desc):
            return loss_fn(tuples(desc), margin, **geometry)

        def compute_loss(params):
            variables = {"params": params, "batch_stats": state.batch_stats}
            out, updates = model.apply(
                variables,
                images,
                points,
                train=True,
                mutable=["batch_stats"],
                rngs={"dropout": rng},
                method="descriptor_and_branches" if branch_weight else None,
                **extra,
            )
            desc, parts = out if branch_weight else (out, {})
            loss, active = loss_of(desc)
            branch_losses = {
                f"loss_{name}": loss_of(part)[0] for name, part in sorted(parts.items())
            }
            total = loss + branch_weight * sum(branch_losses.values())
            distances = tuple_distances(lax.stop_gradient(desc).reshape(b, t, -1))
            return total, (updates, active, branch_losses, distances)

        (loss, (updates, active, branch_losses, distances)), grads = jax.value_and_grad(
            compute_loss, has_aux=True
        )(state.params)
        if axis_name is not None:
            grads, loss, active, branch_losses, distances = lax.pmean(
                (grads, loss, active, branch_losses, distances), axis_name
            )
        grad_norm = optax.tree.norm(grads)
        new_state = state.apply_gradients(
            grads=grads, batch_stats=updates.get("batch_stats", state.batch_stats)
        )
        finite = jnp.isfinite(loss) & jnp.isfinite(grad_norm)
        new_state = jax.tree.map(lambda new, old: jnp.where(finite, new, old), new_state, state)
        metrics = {
            "loss": loss,
            "grad_norm": grad_norm,
            "learning_rate": jnp.asarray(schedule(state.step), jnp.float32),
            "active": active,
            **distances,
            "finite": finite.astype(jnp.float32),
            **branch_losses,  # late_fusion: each branch's own loss, to spot a dominating modality
        }
        return new_state, metrics

    return train_step


def make_embed_step(config):
    """Returns `embed_step(variables, images, points, *, axis_name=None, **extra) -> float32
    [B, D]`.

    images float32 `[B, H, W, 3]` and points float32 `[B, P, 3]` as from
    `preprocess.model_inputs`, extra: `range_images` when data.range_image asks
    (`range_cache.lidar_extras`); inference mode (running BatchNorm statistics).
    """
    check_model_inputs(config)
    model_config = config.model

    def embed_step(variables, images, points, *, axis_name=None, **extra):
        model = build_model(model_config, axis_name=axis_name)
        return model.apply(variables, images, points, train=False, **extra)

    return embed_step
