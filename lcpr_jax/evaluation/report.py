"""results.json and the Markdown tables laid out like the paper's (methods as rows, sequences
as columns)."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_json(results: dict, path: str | os.PathLike) -> Path:
    """Writes `results` atomically (a reader never sees half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(results, indent=2))
    tmp.replace(path)
    return path


def _table(methods: dict, columns: list[str], cell, title: str) -> list[str]:
    mean = len(columns) > 1
    head = ["Method", *columns] + (["Mean"] if mean else [])
    lines = [f"**{title}**", "", "| " + " | ".join(head) + " |"]
    lines.append("|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|")
    for name, per_seq in methods.items():
        values = [cell(per_seq[c]) if c in per_seq else None for c in columns]
        row = [name] + ["-" if v is None else f"{v:.3f}" for v in values]
        if mean:
            known = [v for v in values if v is not None]
            row.append(f"{sum(known) / len(known):.3f}" if known else "-")
        lines.append("| " + " | ".join(row) + " |")
    return lines


def markdown_table(results: dict) -> str:
    """The max F1 table (paper Tables I-V), then recall at 100 % precision and Recall@1.

    `results`: {"protocol", "sequences": [...], "methods": {name: {seq: metrics dict}}, ...}.
    """
    columns = list(results["sequences"])
    methods = results["methods"]
    protocol = results.get("protocol", "loop")
    lines = _table(methods, columns, lambda r: r["max_f1"], f"Max F1 ({protocol} protocol)")
    lines += [""] + _table(
        methods, columns, lambda r: r["recall_at_100_precision"], "Recall at 100 % precision"
    )
    lines += [""] + _table(methods, columns, lambda r: r["recall_at"]["1"], "Recall@1")
    lines += _pose_error_lines(methods, columns)
    counts = ", ".join(
        f"{c}: {r['num_queries']} queries, {r['num_revisits']} revisits"
        for c, r in next(iter(methods.values()), {}).items()
    )
    lines += ["", f"d_pos = {results.get('d_pos')} m"]
    if protocol == "loop":
        lines[-1] += f", min_gap = {results.get('min_gap')} frames"
    if counts:
        lines[-1] += f"; {counts}."
    draws = int(results.get("point_draws", 1))
    if draws > 1:
        lines += [
            f"Network rows: each frame's descriptor is the mean of {draws} random draws of "
            "its points (eval.point_draws); Scan Context reads the first."
        ]
    if results.get("branch_weighting") == "equal":
        lines += [
            "LCPR's branches weigh equally in its global descriptor (model.branch_weighting): "
            "each is L2-normalised before the concatenation."
        ]
    lines += descriptor_branches_lines(results.get("descriptor_branches") or ())
    lines += whitening_lines(results.get("whitening_powers") or {})
    return "\n".join(lines) + "\n"


def descriptor_branches_lines(branches) -> list[str]:
    """The line saying the primary row's descriptor leaves branches out (eval.branches)."""
    if not branches:
        return []
    return [
        f"LCPR's descriptor here is that of its {' + '.join(branches)} branches alone "
        "(eval.branches), not the concatenation of all its branches."
    ]


def whitening_lines(powers: dict) -> list[str]:
    """The line saying which power whitened each "+ whitening" row, and how it was chosen."""
    if not powers:
        return []
    if not any("validation" in record for record in powers.values()):
        values = ", ".join(sorted({f"{r['power']:g}" for r in powers.values()}))
        return [f"Whitened rows: power {values} (eval.whiten_power)."]
    each = ", ".join(f"{row} {record['power']:g}" for row, record in powers.items())
    return [
        "Whitened rows: each row's power chosen on the validation sequences among "
        f"eval.whiten_power and eval.whiten_power_choices ({each})."
    ]


def _pose_error_lines(methods: dict, columns: list[str]) -> list[str]:
    """Rows "+ verification": relative pose error of the accepted true loops and the time a
    query spent verifying; nothing when no method has them."""
    rows = []
    for name, per_seq in methods.items():
        for c in columns:
            r = per_seq.get(c, {})
            if "verify_ms" not in r:
                continue
            err, ms = r.get("pose_error") or {}, r["verify_ms"]
            prep = ms.get("preparing", 0.0)  # results written before frames were prepared
            rows.append(
                f"| {name} | {c} | {err.get('num_loops', '-')} | {_stat(err, 'translation_m')} m "
                f"| {_stat(err, 'yaw_deg')} deg | {ms['registration']:.0f} + {ms['reading']:.1f}"
                f" + {prep:.0f} | {_ms(ms.get('cpu'))} |"
            )
    if not rows:
        return []
    return [
        "",
        "**Accepted true loops: relative pose error (median / 95th percentile) and "
        "verification ms a query (wall: registration + reading + preparing frames; process "
        "CPU time)**",
        "",
        "| Method | Sequence | Loops | Translation | Yaw | ms | CPU ms |",
        "|:---|:---|---:|---:|---:|---:|---:|",
        *rows,
    ]


def _ms(value) -> str:
    return "-" if value is None else f"{value:.0f}"


def _stat(err: dict, key: str) -> str:
    v = err.get(key, {})
    if v.get("median") is None:
        return "-"
    return f"{v['median']:.2f} / {v['p95']:.2f}"
