"""Evaluation: the protocols' runs, reports, plots and the online loop detector.

The metrics live in `lcpr_jax.retrieval` (training validates with them too); they are
re-exported here for callers that import them from evaluation.
"""

from lcpr_jax.retrieval.metrics import PRResult, loop_closure_pr, loop_revisits, split_pr

__all__ = ["PRResult", "loop_closure_pr", "loop_revisits", "split_pr"]
