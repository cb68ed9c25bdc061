"""Deployment: a trained descriptor as descriptor.jaxexport (jax.export), descriptor.onnx and
model.json (`python -m lcpr_jax.export`), and `load` to call the first without model code."""

from lcpr_jax.export.jax_artifact import ExportedDescriptor, load

__all__ = ["ExportedDescriptor", "load"]
