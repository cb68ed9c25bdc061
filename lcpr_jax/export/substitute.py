"""While tracing an export, the model's FPS, kNN and azimuth sort use `export.point_ops`."""

from __future__ import annotations

import contextlib
from unittest import mock

from lcpr_jax.export import point_ops
from lcpr_jax.models import lcpr, point_embed

# (module, name it calls) -> the exportable formulation with the same indices. The modules
# bind these names at import time, so they are swapped where they are looked up.
# The FPS differs per target: XLA is fastest with the two-level argmax, onnxruntime with
# the fewest nodes per loop iteration.
_SUBSTITUTES = {
    "jax": (
        (point_embed, "farthest_point_sample", point_ops.farthest_point_sample),
        (point_embed, "knn_indices", point_ops.knn_indices),
        (lcpr, "azimuth_order", point_ops.azimuth_order),
    ),
    "onnx": (
        (point_embed, "farthest_point_sample", point_ops.farthest_point_sample_few_nodes),
        (point_embed, "knn_indices", point_ops.knn_indices),
        (lcpr, "azimuth_order", point_ops.azimuth_order),
    ),
}
# What the report and model.json say was rewritten, and why.
SUBSTITUTED = {
    "farthest_point_sample": "ops.fps groups the batch two clouds at a time (needs a concrete "
    "batch size); rewritten as one lax.scan over the samples for the whole batch (ONNX: a "
    "Loop whose body reads the last pick by a one-hot sum and picks by ArgMax)",
    "knn_indices": "ops.knn selects through a min tree in a lax.scan of scatters, a few "
    "clouds at a time (needs a concrete batch size); rewritten as direct distances + top_k "
    "(ONNX TopK)",
    "azimuth_order": "stable argsort written as top_k over all centres (ONNX TopK, ties by "
    "the lower index)",
}


@contextlib.contextmanager
def swapped(substitutes):
    """Within the block each `(module, name, replacement)` of `substitutes` has `module.name`
    bound to `replacement`; the originals are put back afterwards, also on error."""
    with contextlib.ExitStack() as stack:
        for module, name, replacement in substitutes:
            stack.enter_context(mock.patch.object(module, name, replacement))
        yield


def exportable_point_ops(target: str = "jax"):
    """Within the block, LCPR and the baselines built on PointEmbed trace the export
    formulations for `target` ("jax" or "onnx"); the originals are put back afterwards,
    also on error."""
    return swapped(_SUBSTITUTES[target])
