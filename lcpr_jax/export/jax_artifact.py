"""`descriptor.jaxexport`: the descriptor serialised by jax.export, and `load` to call it."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np

from lcpr_jax.errors import DataError
from lcpr_jax.export.descriptor import DescriptorSpec
from lcpr_jax.export.substitute import exportable_point_ops

JAX_FILE = "descriptor.jaxexport"
PLATFORMS = ("cpu", "cuda")


def export_jax(fn, spec: DescriptorSpec, platforms=PLATFORMS) -> jax.export.Exported:
    """`fn` exported with a symbolic batch size `b` shared by every input, for `platforms`."""
    (batch,) = jax.export.symbolic_shape("b")
    args = [jax.ShapeDtypeStruct((batch, *s.shape), np.dtype(s.dtype)) for s in spec.inputs]
    with exportable_point_ops():
        return jax.export.export(jax.jit(fn), platforms=tuple(platforms))(*args)


def write_jax(exported: jax.export.Exported, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.write_bytes(exported.serialize())
    return path


class ExportedDescriptor:
    """A deserialised `descriptor.jaxexport`: `self(images, points[, range_images])` -> `[b, D]`.

    Needs only JAX: no config, no model code, no checkpoint.
    """

    def __init__(self, exported: jax.export.Exported, path: Path):
        self.exported = exported
        self.path = path
        self._call = jax.jit(exported.call)

    @property
    def input_shapes(self) -> list[tuple]:
        """Shapes of the inputs after the batch axis, e.g. [(48, 128, 3), (1024, 3)]."""
        return [tuple(int(d) for d in a.shape[1:]) for a in self.exported.in_avals]

    def __call__(self, *arrays) -> jax.Array:
        return self._call(*arrays)


def load(path: str | os.PathLike) -> ExportedDescriptor:
    """The callable of an export: a `descriptor.jaxexport` file or the folder holding one."""
    path = Path(path)
    if path.is_dir():
        path = path / JAX_FILE
    try:
        data = bytearray(path.read_bytes())
    except OSError as err:
        raise DataError(f"{path}: cannot be read ({err.strerror}); expected a {JAX_FILE}") from err
    try:
        exported = jax.export.deserialize(data)
    except Exception as err:  # flatbuffers and version checks raise assorted types
        raise DataError(
            f"{path}: not a jax.export artefact readable by jax {jax.__version__} "
            f"({type(err).__name__})"
        ) from err
    return ExportedDescriptor(exported, path)
