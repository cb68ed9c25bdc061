"""The precision-recall figure: one colour per method, one line style per post-processing."""

from __future__ import annotations

import numpy as np

from lcpr_jax.evaluation import plots
from lcpr_jax.retrieval import metrics

ROWS = [
    "LCPR",
    "LCPR + whitening",
    "LCPR image branch",
    "LCPR image branch + whitening",
    "LCPR point branch",
    "LCPR point branch + whitening",
    "LCPR fusion branch",
    "LCPR fusion branch + whitening",
    "LCPR (untrained)",
    "Scan Context",
    "LCPR + verification",
    "Scan Context + verification",
]


def test_a_method_keeps_its_colour_and_its_post_processing_picks_the_line():
    styles = plots.curve_styles(ROWS)
    assert styles["LCPR"] == (styles["LCPR + whitening"][0], "-")
    assert styles["LCPR + whitening"][1] == "--"
    assert styles["LCPR + verification"] == (styles["LCPR"][0], ":")
    assert styles["Scan Context + verification"] == (styles["Scan Context"][0], ":")
    methods = [name for name in ROWS if " + " not in name]
    assert len({styles[name][0] for name in methods}) == len(methods)
    # twelve rows on the old one-colour-a-row cycle of ten repeated colours; now no two
    # rows look the same
    assert len(set(styles.values())) == len(ROWS)


def test_more_methods_than_ten_still_get_their_own_colours():
    names = [f"method {i}" for i in range(13)]
    assert len({colour for colour, _ in plots.curve_styles(names).values()}) == 13


def test_the_figure_is_written(tmp_path):
    rng = np.random.default_rng(0)
    positions = np.cumsum(rng.normal(size=(60, 3)), axis=0)
    positions[40:] = positions[:20] + 0.5  # a revisit, so there are loops to find
    descriptors = rng.normal(size=(60, 8))
    curve = metrics.loop_closure_pr(descriptors, positions, 3.0, 10)
    path = plots.plot_pr_curves({name: curve for name in ROWS}, tmp_path / "pr.png", "loop")
    assert path.stat().st_size > 10_000
