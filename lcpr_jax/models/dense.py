"""`Dense`: flax's Dense layer with the product of `ops.matmul.rows_matmul`.

The forward is the same product; the backward computes the weight gradient as a batched
product over row chunks (`ops.matmul.weight_grad`), which XLA's CPU backend runs without
the transposed copy of the output gradient it inserts for one x^T g over `[B, T, O]`.
Paper size, batch 16, value_and_grad of one Dense + GELU alone (CPU time, shared machine):
IRFFN's fc1 `[16, 376, 256] -> 1024` 313 -> 107 ms, NeXtVLAD's cluster logits
`[16, 376, 512] -> 512` 149 -> 83 ms, a point-encoder Dense `[16, 256, 256] -> 256`
29 -> 17 ms; the gradients were bit-identical there (one chunk).
"""

from functools import partial

import flax.linen as nn

from lcpr_jax.ops.matmul import dense_dot_general

Dense = partial(nn.Dense, dot_general=dense_dot_general)

__all__ = ["Dense"]
