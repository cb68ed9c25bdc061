"""Figures: precision-recall curves of every method on one plot, and a t-SNE of descriptors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only; works without a display
    import matplotlib.pyplot as plt

    return plt


# A row's post-processing after " + " in its name: the same method keeps its colour, and
# the line says what was done to it, so a dozen rows stay readable on one plot.
_LINE_STYLES = {"": "-", "whitening": "--", "verification": ":"}
_OTHER_LINE_STYLE = "-."


def curve_styles(names) -> dict[str, tuple[str, str]]:
    """{row name: (colour, line style)}: one colour per method, one style per post-processing.

    "LCPR", "LCPR + whitening" and "LCPR + verification" share a colour and differ in line
    style (solid, dashed, dotted); "Scan Context" gets the next colour.
    """
    names = list(names)
    methods = list(dict.fromkeys(_method(name) for name in names))
    palette = _palette(len(methods))
    styles = {}
    for name in names:
        step = name.partition(" + ")[2].split(" ")[0]
        line = _LINE_STYLES.get(step, _OTHER_LINE_STYLE)
        styles[name] = (palette[methods.index(_method(name))], line)
    return styles


def _method(name: str) -> str:
    return name.partition(" + ")[0]


def _palette(n: int) -> list[str]:
    from matplotlib import colormaps, colors

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [colors.to_hex(cmap(i % cmap.N)) for i in range(n)]


def plot_pr_curves(curves: dict, path: str | os.PathLike, title: str = "") -> Path:
    """One PNG with a precision-recall curve per method, the legend beside the axes.

    Args:
      curves: {method name: PRResult}.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4.5), dpi=120)
    styles = curve_styles(curves)
    for name, res in curves.items():
        if len(res.recall):
            colour, line = styles[name]
            label = f"{name} (F1 {res.max_f1:.3f})"
            ax.plot(res.recall, res.precision, label=label, lw=1.5, color=colour, ls=line)
    ax.set(xlabel="Recall", ylabel="Precision", xlim=(0, 1.02), ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def place_labels(positions, cell_m: float = 25.0) -> np.ndarray:
    """int `[N]`: the id of the `cell_m` x `cell_m` ground cell of each position (x, y)."""
    cells = np.floor(np.asarray(positions, np.float64)[:, :2] / cell_m).astype(np.int64)
    _, labels = np.unique(cells, axis=0, return_inverse=True)
    return labels.reshape(-1)


def plot_tsne(
    descriptors, positions, path: str | os.PathLike, title: str = "", seed: int = 0
) -> Path | None:
    """t-SNE of `[N, D]` descriptors coloured by place (25 m cells); None without scikit-learn."""
    try:
        from sklearn.manifold import TSNE
    except ImportError:
        return None
    desc = np.asarray(descriptors, np.float64)
    perplexity = float(min(30.0, max(2.0, (len(desc) - 1) / 3)))
    emb = TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(desc)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5), dpi=120)
    ax.scatter(emb[:, 0], emb[:, 1], c=place_labels(positions), cmap="tab20", s=6)
    ax.set(title=title or "t-SNE of descriptors, coloured by 25 m place cell")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
