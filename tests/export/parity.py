"""Largest absolute difference of exported descriptors from the trained model's, per runtime."""

import jax
import numpy as np

from lcpr_jax.export import load
from lcpr_jax.export.onnx_artifact import OnnxDescriptor
from lcpr_jax.models import build_model

TOLERANCE = 1e-4


# Compiled functions kept between tests of one session: each compile of a model costs
# seconds, and several tests run the same export.
_CACHE = {}


def model_descriptors(config, variables, inputs) -> np.ndarray:
    """The trained model (the repository's ops and modules) on preprocessed inputs."""
    key = ("model", id(variables))
    if key not in _CACHE:
        model = build_model(config.model)

        def forward(images, points, *range_images):
            extra = {"range_images": range_images[0]} if range_images else {}
            return model.apply(variables, images, points, train=False, **extra)

        _CACHE[key] = jax.jit(forward)
    return np.asarray(_CACHE[key](*inputs))


def exported_differences(out_dir, inputs, want, batches=(1, 16)) -> dict:
    """{(runtime, batch): max |exported - want|} over every frame, batch by batch."""
    key = ("export", str(out_dir))
    if key not in _CACHE:
        _CACHE[key] = {"jax": load(out_dir), "onnx": OnnxDescriptor(out_dir)}
    runtimes = _CACHE[key]
    diffs = {}
    n = len(inputs[0])
    for name, run in runtimes.items():
        for batch in batches:
            got = np.concatenate(
                [np.asarray(run(*(a[i : i + batch] for a in inputs))) for i in range(0, n, batch)]
            )
            assert got.shape == want.shape, (name, batch, got.shape)
            diffs[(name, batch)] = float(np.abs(got - want).max())
    return diffs
