"""Whether loaded checkpoint variables are those of the config's model: one sentence if not.

A checkpoint folder copied from another run (another model, other sizes) restores without
complaint, since Orbax reads the shapes it was saved with; applied to this config's model
it would fail deep inside Flax. This compares the two trees first.
"""

from __future__ import annotations

import jax
import numpy as np

from lcpr_jax.errors import CheckpointError
from lcpr_jax.models.inputs import reads_images


def _shapes(tree) -> dict[str, tuple]:
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(path): tuple(np.shape(leaf)) for path, leaf in leaves}


def _traced_variables(model, data_config) -> dict:
    """`model.init`'s params and batch_stats for `data_config`'s sizes, traced only
    (jax.eval_shape: no weights are computed)."""
    h, w = data_config.image_size
    images = jax.ShapeDtypeStruct((1, h, w, 3), np.float32) if reads_images(model) else None
    points = jax.ShapeDtypeStruct((1, int(data_config.num_points), 3), np.float32)
    init = lambda i, p: model.init(jax.random.key(0), i, p, train=False)  # noqa: E731
    shaped = jax.eval_shape(init, images, points)
    return {k: shaped[k] for k in ("params", "batch_stats") if k in shaped}


def model_shapes(model, data_config) -> dict[str, tuple]:
    """{path: shape} of `model.init`'s params and batch_stats for `data_config`'s sizes."""
    return _shapes(_traced_variables(model, data_config))


def modules_of(model, data_config) -> dict[str, set[str]]:
    """{"params" / "batch_stats": the names of `model`'s top-level modules holding them}."""
    return {kind: set(tree) for kind, tree in _traced_variables(model, data_config).items()}


def check_variables_fit(variables, model, data_config, source: str) -> None:
    """CheckpointError naming `source` when `variables` ({"params", "batch_stats"}) are not
    shaped as `model`'s for `data_config`."""
    want = model_shapes(model, data_config)
    got = _shapes({k: variables[k] for k in ("params", "batch_stats") if variables.get(k)})
    if got == want:
        return
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    wrong = sorted(k for k in set(want) & set(got) if want[k] != got[k])
    if wrong:
        k = wrong[0]
        first = f"{k} is {got[k]}, the model's is {want[k]}"
    elif missing:
        first = f"it lacks {missing[0]}"
    else:
        first = f"it has {extra[0]}, which the model lacks"
    raise CheckpointError(
        f"{source}: holds another model's parameters ({first}; {len(wrong)} shapes differ, "
        f"{len(missing)} missing, {len(extra)} extra), expected this config's model"
    )
