"""`descriptor.onnx`: the descriptor converted by jax2onnx, and an onnxruntime runner for it."""

from __future__ import annotations

import contextlib
import io
import logging
import os
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError
from lcpr_jax.export.descriptor import DescriptorSpec
from lcpr_jax.export.substitute import exportable_point_ops

ONNX_FILE = "descriptor.onnx"
# Opset 21 runs on onnxruntime >= 1.20 (and TensorRT 10); nothing newer is needed.
OPSET = 21
OUTPUT_NAME = "descriptor"


@contextlib.contextmanager
def _flax_max_pool_unpatched():
    """jax2onnx 0.13 replaces `flax.linen.max_pool` while converting by a function that takes
    `window_shape` only by keyword, which breaks `nn.max_pool(x, (2, 2), ...)` (NetVLAD's VGG,
    the baselines' ResNet stem). Without that patch flax's own max_pool lowers to
    `lax.reduce_window_max`, which jax2onnx converts (MaxPool)."""
    try:
        from jax2onnx.plugins.flax.linen.max_pool import MaxPoolPlugin
    except ImportError:  # another jax2onnx layout: nothing to undo
        yield
        return
    saved = MaxPoolPlugin.__dict__["binding_specs"]
    MaxPoolPlugin.binding_specs = classmethod(lambda cls: [])
    try:
        yield
    finally:
        MaxPoolPlugin.binding_specs = saved


def export_onnx(fn, spec: DescriptorSpec, path: str | os.PathLike, opset: int = OPSET) -> Path:
    """Converts `fn` to ONNX at `path` with a symbolic batch `b` and the spec's input names."""
    from jax2onnx import to_onnx

    shapes = [("b", *s.shape) for s in spec.inputs]
    # jax2onnx prints plugin debug lines and onnx_ir warns about untyped shape constants;
    # neither says anything about the result, which the parity tests check.
    # Its plugin scan also warns, with tracebacks, about dm_pix plugins this jax cannot load.
    logging.getLogger("onnx_ir").setLevel(logging.ERROR)
    logging.getLogger("jax2onnx.plugins.plugin_system").setLevel(logging.ERROR)
    quiet = contextlib.redirect_stdout(io.StringIO())
    with exportable_point_ops("onnx"), _flax_max_pool_unpatched(), quiet:
        model = to_onnx(
            fn,
            shapes,
            opset=opset,
            model_name="lcpr_descriptor",
            input_names=[s.name for s in spec.inputs],
            output_names=[OUTPUT_NAME],
        )
    path = Path(path)
    path.write_bytes(model.SerializeToString())
    return path


class OnnxDescriptor:
    """`self(images, points[, range_images])` -> float32 `[b, D]` through onnxruntime (CPU)."""

    def __init__(self, path: str | os.PathLike, threads: int = 0):
        import onnxruntime as ort

        path = Path(path)
        if path.is_dir():
            path = path / ONNX_FILE
        if not path.is_file():
            raise DataError(f"{path}: no such file; expected a {ONNX_FILE} written by the export")
        options = ort.SessionOptions()
        options.log_severity_level = 3  # graph clean-up notes are not problems
        # Spinning worker threads cost up to 2x on a busy 2-core machine (measured at paper
        # size, batch 1); idle threads then sleep instead.
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        if threads:
            options.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(
                str(path), options, providers=["CPUExecutionProvider"]
            )
        except Exception as err:  # onnxruntime raises its own exception types
            raise DataError(f"{path}: onnxruntime cannot load it ({type(err).__name__})") from err
        self.path = path
        # An input the function ignores (the points of NetVLAD) may be absent from the graph.
        self.input_names = [i.name for i in self.session.get_inputs()]

    def __call__(self, *arrays, names=("images", "points", "range_images")) -> np.ndarray:
        feeds = {n: np.asarray(a, np.float32) for n, a in zip(names, arrays, strict=False)}
        return self.session.run([OUTPUT_NAME], {n: feeds[n] for n in self.input_names})[0]
