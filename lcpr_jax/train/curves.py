"""Training curves from a workdir's metrics.jsonl: `python -m lcpr_jax.train.curves DIR`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lcpr_jax.errors import DataError


def read_metrics(path: Path) -> list[dict]:
    """Records of metrics.jsonl; a torn last line (a run killed mid-write) is skipped."""
    records = []
    lines = path.read_text().splitlines()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            if number == len(lines):
                break
            raise DataError(f"{path}: line {number} is not JSON ({err.msg})") from err
    return records


def plot_curves(workdir: str | Path, out: str | Path | None = None) -> Path:
    """Loss (and active-triplet fraction) against step beside validation max F1 / Recall@1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    workdir = Path(workdir)
    path = workdir / "metrics.jsonl"
    if not path.is_file():
        raise DataError(f"{path}: not found; train a run in {workdir} first")
    records = read_metrics(path)
    train = [r for r in records if "loss" in r]
    val = [r for r in records if "val_max_f1" in r]
    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax_loss.plot([r["step"] for r in train], [r["loss"] for r in train], label="loss")
    # late_fusion's per-branch losses: a branch far below the others dominates (MinkLoc++).
    for key in sorted(k for k in (train[0] if train else {}) if k.startswith("loss_")):
        ax_loss.plot([r["step"] for r in train], [r.get(key) for r in train], label=key)
    if train and "active" in train[0]:
        ax_loss.plot(
            [r["step"] for r in train], [r["active"] for r in train], "--", label="active triplets"
        )
    ax_loss.set_xlabel("step")
    ax_loss.set_title("training")
    ax_loss.legend()
    ax_loss.grid(alpha=0.3)
    for key, label in (("val_max_f1", "max F1"), ("val_recall@1", "Recall@1")):
        ax_val.plot([r["step"] for r in val], [r.get(key) for r in val], "o-", label=label)
    ax_val.set_ylim(0, 1.02)
    ax_val.set_xlabel("step")
    ax_val.set_title("validation (loop protocol)")
    ax_val.legend()
    ax_val.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out) if out else workdir / "training_curves.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("workdir", help="training workdir holding metrics.jsonl")
    parser.add_argument("--out", help="PNG to write (default DIR/training_curves.png)")
    args = parser.parse_args(argv)
    try:
        out = plot_curves(args.workdir, args.out)
    except DataError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
