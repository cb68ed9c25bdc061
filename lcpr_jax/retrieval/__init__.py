"""Place retrieval over descriptors: nearest-neighbour search and the protocols' precision-recall.

NumPy only and model-free, so training, evaluation and Scan Context share it from below.
"""

from lcpr_jax.retrieval.metrics import PRResult, loop_closure_pr, loop_revisits, split_pr

__all__ = ["PRResult", "loop_closure_pr", "loop_revisits", "split_pr"]
