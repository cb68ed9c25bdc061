"""Training curves from a workdir's metrics.jsonl: `python -m lcpr_jax.train.curves DIR`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lcpr_jax.errors import DataError, LcprError, OutputError, writable_file
from lcpr_jax.train.metrics_log import METRICS_FILE, read_metrics_file

# Formats matplotlib writes on its own (Agg with Pillow, its PDF, SVG and PostScript
# backends); "pgf" needs LaTeX and "raw" / "rgba" are no image files a viewer opens.
PLOT_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def checked_plot_path(out: str | Path, what: str) -> Path:
    """`out` as a Path once its extension is a format of PLOT_FORMATS and the file can be
    written (its missing folders are made when the plot is saved), else OutputError
    naming `what` and `out`."""
    out = writable_file(out, what)  # first: a folder given is told as one
    fmt = out.suffix[1:].lower()
    if fmt not in PLOT_FORMATS:
        given = f"extension .{fmt}" if fmt else "no extension"
        raise OutputError(
            f"{what} {out}: {given}, expected one of " + ", ".join(f".{f}" for f in PLOT_FORMATS)
        )
    return out


def curve_series(records: list[dict]) -> dict[str, dict[str, tuple[list, list]]]:
    """What each panel plots: {panel: {label: (steps, values)}} for panels "loss",
    "triplets" (active fraction, mean positive / hardest-negative descriptor distance) and
    "validation" (max F1 of the global descriptor and of each branch, Recall@1); plus
    "mining": {"refresh": (steps, seconds)} where hard negatives were mined."""

    def series(rows, key):
        kept = [r for r in rows if isinstance(r.get(key), (int, float))]
        return [r["step"] for r in kept], [r[key] for r in kept]

    train = [r for r in records if "loss" in r]
    val = [r for r in records if "val_max_f1" in r]
    keys = sorted({k for r in train for k in r})
    val_keys = sorted({k for r in val for k in r})
    panels = {
        # late_fusion's per-branch losses: a branch far below the others dominates (MinkLoc++).
        "loss": {
            k: series(train, k) for k in ["loss"] + [k for k in keys if k.startswith("loss_")]
        },
        "triplets": {
            label: series(train, key)
            for key, label in (
                ("active", "active fraction"),
                ("pos_dist", "d(query, positive)"),
                ("neg_dist", "d(query, hardest negative)"),
            )
            if key in keys
        },
        "validation": {"max F1 (global)": series(val, "val_max_f1")},
        "mining": {"refresh": series(records, "mining_s")},
    }
    for key in val_keys:
        if key.startswith("val_max_f1_"):
            panels["validation"][f"max F1 {key[len('val_max_f1_') :]}"] = series(val, key)
    if "val_recall@1" in val_keys:
        panels["validation"]["Recall@1 (global)"] = series(val, "val_recall@1")
    return panels


def plot_curves(workdir: str | Path, out: str | Path | None = None) -> Path:
    """Loss, triplet statistics and validation max F1 (global and per branch) against step;
    dotted vertical lines where hard negatives were mined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    workdir = Path(workdir)
    path = workdir / METRICS_FILE
    if not path.is_file():
        raise DataError(f"{path}: not found; train a run in {workdir} first")
    out = checked_plot_path(out or workdir / "training_curves.png", "--out" if out else "plot")
    panels = curve_series(read_metrics_file(path))
    titles = {
        "loss": "training loss",
        "triplets": "triplets (descriptor distances)",
        "validation": "validation (loop protocol)",
    }
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    refresh_steps = panels["mining"]["refresh"][0]
    for ax, (name, title) in zip(axes, titles.items(), strict=True):
        for label, (steps, values) in panels[name].items():
            style = "o-" if name == "validation" else "-"
            ax.plot(steps, values, style, label=label, markersize=3)
        for step in refresh_steps:
            ax.axvline(step, color="grey", linestyle=":", linewidth=0.8)
        ax.set_xlabel("step")
        ax.set_title(title)
        if panels[name]:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[2].set_ylim(0, 1.02)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)  # as the evaluation plots do
    # Saved beside and renamed: an earlier plot stays whole if saving fails.
    partial = out.with_name(f".{out.name}.partial")
    try:
        fig.savefig(partial, dpi=110, format=out.suffix[1:].lower())
        partial.replace(out)
    finally:
        plt.close(fig)
        partial.unlink(missing_ok=True)  # left only when saving failed
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.train.curves",
        description="Plot a training workdir's metrics.jsonl (loss, triplet statistics, "
        "validation max F1 and Recall@1 against step) into DIR/training_curves.png.",
    )
    parser.add_argument("workdir", metavar="DIR", help="training workdir holding metrics.jsonl")
    parser.add_argument(
        "--out",
        help="image to write, its folder made when missing (default: DIR/training_curves.png); "
        "extension one of " + ", ".join(f".{f}" for f in PLOT_FORMATS),
    )
    args = parser.parse_args(argv)
    try:
        out = plot_curves(args.workdir, args.out)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
