"""Parameter counts per branch and block, and forward FLOPs from XLA's cost analysis.

python -m lcpr_jax.models.summary --config configs/default.py:paper
"""

from __future__ import annotations

import sys

import numpy as np
from absl import app, flags

from lcpr_jax.command_line import define_config_file, parse_flags, refuse_arguments
from lcpr_jax.errors import ConfigError, LcprError, checked_count

_CONFIG = define_config_file("configs/default.py", "Config file[:variant].")
_BATCH = flags.DEFINE_integer("batch", 1, "Frames per forward for the FLOP count.", lower_bound=1)
_TRAIN = flags.DEFINE_bool("train", False, "Also count a train-mode forward + backward.")

# Which branch each top-level module serves (the fusion branch also uses both encoders).
BRANCH_OF = {
    "image_embed": "image",
    "image_encoder": "image",
    "image_vlad": "image",
    "point_embed": "points",
    "point_encoder": "points",
    "point_vlad": "points",
    "interaction_stage": "fusion",
    "fusion": "fusion",
    "fusion_vlad": "fusion",
}


def count(tree) -> int:
    import jax

    return int(sum(np.prod(x.shape) for x in jax.tree.leaves(tree)))


def input_specs(config, batch: int):
    """Shapes of a batch of `batch` frames; ConfigError naming a size below 1 (XLA's own
    error would come from deep inside the first trace)."""
    import jax
    import jax.numpy as jnp

    checked_count(batch, "--batch")
    size = tuple(config.data.image_size)
    if len(size) != 2:
        raise ConfigError(f"data.image_size={size!r}: expected (height, width)")
    height, width = (checked_count(v, "data.image_size") for v in size)
    num_points = checked_count(config.data.num_points, "data.num_points")
    images = jax.ShapeDtypeStruct((batch, height, width, 3), jnp.float32)
    points = jax.ShapeDtypeStruct((batch, num_points, 3), jnp.float32)
    return images, points


def flops_of(compiled) -> float:
    """FLOPs XLA's cost analysis reports for a compiled computation (NaN if it reports none)."""
    cost = compiled.cost_analysis()
    if isinstance(cost, (list, tuple)):
        cost = cost[0] if cost else {}
    return float((cost or {}).get("flops", float("nan")))


def forward_flops(model, variables, images, points) -> float:
    import jax

    return flops_of(jax.jit(model.apply).lower(variables, images, points).compile())


def train_flops(model, variables, images, points) -> float:
    import jax
    import jax.numpy as jnp

    def loss(params, batch_stats, images, points):
        out, _ = model.apply(
            {"params": params, "batch_stats": batch_stats},
            images,
            points,
            train=True,
            mutable=["batch_stats"],
        )
        return jnp.sum(out[:, 0])

    lowered = jax.jit(jax.grad(loss)).lower(
        variables["params"], variables["batch_stats"], images, points
    )
    return flops_of(lowered.compile())


def summarize(config, batch: int = 1, train: bool = False) -> str:
    """The printed table for `config` (model built with build_model)."""
    import jax

    from lcpr_jax.models import build_model, descriptor_dim

    model = build_model(config.model)
    images, points = input_specs(config, batch)
    variables = jax.eval_shape(model.init, jax.random.key(0), images, points)
    params = variables["params"]
    lines = [
        f"LCPR model '{config.model.name}', variant {config.get('variant', '?')}: "
        f"images {tuple(images.shape[1:])}, points {tuple(points.shape[1:])}, "
        f"descriptor {descriptor_dim(config.model)} ({' + '.join(config.model.branches)})",
        f"{'block':<44}{'params':>12}",
    ]
    per_branch: dict[str, int] = {}
    for top, sub in params.items():
        n = count(sub)
        branch = BRANCH_OF.get(top, "other")
        per_branch[branch] = per_branch.get(branch, 0) + n
        lines.append(f"{top:<44}{n:>12,}")
        for name, leaf in sub.items():
            if isinstance(leaf, dict) or hasattr(leaf, "items"):
                lines.append(f"  {top + '/' + name:<42}{count(leaf):>12,}")
    lines.append(f"{'total':<44}{count(params):>12,}")
    for branch, n in per_branch.items():
        lines.append(f"{'branch ' + branch:<44}{n:>12,}")
    lines.append(f"BN statistics: {count(variables.get('batch_stats', {})):,} values")
    fwd = forward_flops(model, variables, images, points)
    lines.append(
        f"forward FLOPs (XLA cost analysis, batch {batch}): {fwd / 1e9:.2f} GFLOP, "
        f"{fwd / batch / 1e9:.2f} GFLOP a frame"
    )
    if train:
        tr = train_flops(model, variables, images, points)
        lines.append(
            f"train forward+backward FLOPs: {tr / 1e9:.2f} GFLOP, {tr / batch / 1e9:.2f} a frame"
        )
    return "\n".join(lines)


def main(argv) -> int:
    refuse_arguments(argv)
    try:
        print(summarize(_CONFIG.value, _BATCH.value, _TRAIN.value))
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
