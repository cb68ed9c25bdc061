"""The exported function: preprocessed inputs -> L2-normalised descriptor, weights baked in."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import numpy as np

from lcpr_jax.data.range_cache import range_image_params
from lcpr_jax.models import build_model, descriptor_dim


@dataclass(frozen=True)
class InputSpec:
    """One input of the exported function; the leading (batch) axis is left out of `shape`."""

    name: str
    shape: tuple[int, ...]
    dtype: str = "float32"


@dataclass(frozen=True)
class DescriptorSpec:
    """The inputs and output width of a config's exported descriptor."""

    inputs: tuple[InputSpec, ...]
    descriptor_dim: int

    @classmethod
    def from_config(cls, config) -> DescriptorSpec:
        """images `[b, H, W, 3]`, points `[b, P, 3]`, and range_images `[b, h, w]` when the
        model reads range images of the full scans (data.range_image, overlap_transformer)."""
        height, width = (int(s) for s in config.data.image_size)
        inputs = [
            InputSpec("images", (height, width, 3)),
            InputSpec("points", (int(config.data.num_points), 3)),
        ]
        params = range_image_params(config.data)
        if params is not None:
            inputs.append(InputSpec("range_images", (params["height"], params["width"])))
        return cls(tuple(inputs), int(descriptor_dim(config.model)))

    def example(self, batch: int, seed: int = 0) -> list[np.ndarray]:
        """Random float32 inputs of batch size `batch` (for tracing and smoke checks)."""
        rng = np.random.default_rng(seed)
        return [rng.normal(size=(batch, *s.shape)).astype(np.float32) for s in self.inputs]


def descriptor_function(config, variables) -> Callable:
    """`f(images, points[, range_images]) -> float32 [b, D]`, the model of `config` in
    inference mode with `variables` closed over (they become constants of the export)."""
    model = build_model(config.model)
    spec = DescriptorSpec.from_config(config)
    names = [s.name for s in spec.inputs]
    variables = jax.tree.map(np.asarray, dict(variables))

    def descriptor(*arrays):
        extra = dict(zip(names[2:], arrays[2:], strict=True))
        return model.apply(variables, arrays[0], arrays[1], train=False, **extra)

    return descriptor
