"""`train.lr_scales`: a learning-rate multiplier for some of the model's top-level modules.

"image_*:0.1" trains the image branch (`image_embed`, `image_encoder`, `image_vlad`) at a
tenth of the learning rate, "image_*:0" freezes its weights: what a fine-tuning recipe does
with a branch started from another run (`train.init_from`) so that the joint training does
not wear it down. The multiplier scales the optimiser's whole update of the module, its
weight decay too; BatchNorm statistics are not weights and still follow the data.
"""

from __future__ import annotations

import fnmatch
import sys

import jax
import optax

from lcpr_jax.errors import ConfigError
from lcpr_jax.lr_scales_spec import parse_lr_scales


def module_scales(spec: str, module_names) -> dict[str, float]:
    """{module: scale} for the modules `spec` names (the last matching pattern wins);
    ConfigError when a pattern matches none of `module_names`."""
    names = sorted(module_names)
    scales = {}
    for pattern, scale in parse_lr_scales(spec):
        matched = fnmatch.filter(names, pattern)
        if not matched:
            raise ConfigError(
                f"train.lr_scales={spec!r}: {pattern!r} names no module of this model "
                f"(its modules: {', '.join(names)})"
            )
        scales.update(dict.fromkeys(matched, scale))
    return {name: s for name, s in scales.items() if s != 1.0}


def scale_module_updates(scales: dict[str, float]) -> optax.GradientTransformation:
    """Multiplies the updates of each top-level module in `scales` by its scale."""

    def update(updates, state, params=None):
        del params

        def scaled(path, u):
            return u * scales[path[0].key] if path[0].key in scales else u

        return jax.tree_util.tree_map_with_path(scaled, updates), state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def with_module_scales(tx: optax.GradientTransformation, scales: dict[str, float]):
    """`tx` followed by `scales`' multipliers (`module_scales`); `tx` itself when there are
    none (so checkpoints of runs without them keep their optimiser-state layout)."""
    return optax.chain(tx, scale_module_updates(scales)) if scales else tx


def describe_scales(spec: str, scales: dict[str, float]) -> None:
    listed = ", ".join(f"{name} x{scale:g}" for name, scale in sorted(scales.items()))
    print(f"train.lr_scales {spec}: learning rate {listed or 'unchanged'}", file=sys.stderr)
