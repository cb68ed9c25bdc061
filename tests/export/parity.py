"""Largest absolute difference of exported descriptors from the trained model's, per runtime."""

import jax
import numpy as np

from lcpr_jax.export import load
from lcpr_jax.export.onnx_artifact import OnnxDescriptor
from lcpr_jax.models import build_model

TOLERANCE = 1e-4


def model_descriptors(config, variables, inputs) -> np.ndarray:
    """The trained model (the repository's ops and modules) on preprocessed inputs."""
    model = build_model(config.model)
    forward = jax.jit(lambda *a: model.apply(variables, a[0], a[1], train=False))
    return np.asarray(forward(*inputs))


def exported_differences(out_dir, inputs, want, batches=(1, 16)) -> dict:
    """{(runtime, batch): max |exported - want|} over every frame, batch by batch."""
    runtimes = {"jax": load(out_dir), "onnx": OnnxDescriptor(out_dir)}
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
