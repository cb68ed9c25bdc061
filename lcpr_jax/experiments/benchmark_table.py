"""The cross-scene table: evaluate() results of several protocol groups merged into one
Markdown table laid out like the paper's Tables I-III (methods as rows, challenges as columns)."""

from __future__ import annotations

from dataclasses import dataclass

from lcpr_jax.errors import ConfigError

PRIMARY = "LCPR"
SCAN_CONTEXT = "Scan Context"


@dataclass(frozen=True)
class Column:
    """One challenge: `loop` over one sequence, or `split` with a database then a query."""

    name: str
    protocol: str
    sequences: tuple[str, ...]

    @property
    def result_key(self) -> str:
        """The set name evaluate() gives this column (the loop or the query sequence)."""
        return self.sequences[-1]


def parse_columns(specs) -> list[Column]:
    """`config.benchmark.columns` ((name, protocol, sequences), ...) -> checked Columns."""
    out = []
    for spec in specs:
        name, protocol, seqs = spec[0], spec[1], tuple(str(s) for s in spec[2])
        want = {"loop": 1, "split": 2}.get(protocol)
        if want is None or len(seqs) != want:
            raise ConfigError(
                f"benchmark column {name!r}: protocol {protocol!r} with sequences {seqs}, "
                "expected 'loop' with one sequence or 'split' with a database and a query"
            )
        out.append(Column(str(name), protocol, seqs))
    return out


def row_name(method: str) -> str:
    """evaluate()'s method name -> the table's row name ("LCPR image branch" -> "image
    branch", "LCPR (untrained)" -> "untrained"); other rows keep their names."""
    if method.startswith(PRIMARY + " "):
        return method[len(PRIMARY) + 1 :].strip("()")
    return method


def merge(columns: list[Column], results: dict[str, dict]) -> dict:
    """One benchmark dict from evaluate() results.

    Args:
      columns: the table columns.
      results: {column name: results dict of the evaluate() call that scored it}.
    Returns:
      {"columns": [names], "methods": {row: {column: {"max_f1", "recall_at_100_precision",
      "recall@1", "num_queries", "num_revisits"}}}}; rows in the order they first appear.
    """
    methods: dict[str, dict] = {}
    for col in columns:
        res = results[col.name]
        for method, per_set in res["methods"].items():
            if col.result_key not in per_set:
                continue
            r = per_set[col.result_key]
            methods.setdefault(row_name(method), {})[col.name] = {
                "max_f1": float(r["max_f1"]),
                "recall_at_100_precision": float(r["recall_at_100_precision"]),
                "recall@1": float(r["recall_at"].get("1", float("nan"))),
                "num_queries": int(r["num_queries"]),
                "num_revisits": int(r["num_revisits"]),
            }
    return {"columns": [c.name for c in columns], "methods": methods}


def shortfalls(bench: dict) -> list[str]:
    """Where the fused descriptor is not ahead of another row (a branch, Scan Context, the
    untrained network, a baseline or ablation run): "column: row max F1 x >= LCPR y" lines."""
    methods = bench["methods"]
    out = []
    for col in bench["columns"]:
        ours = methods.get(PRIMARY, {}).get(col)
        if ours is None:
            continue
        # "+ verification" / "+ sequence" rows post-process a search, they are not rivals.
        for row in (r for r in methods if r != PRIMARY and "+ " not in r):
            other = methods.get(row, {}).get(col)
            if other is not None and other["max_f1"] >= ours["max_f1"]:
                out.append(
                    f"{col}: {row} max F1 {other['max_f1']:.3f} >= LCPR {ours['max_f1']:.3f}"
                )
    return out


def markdown(bench: dict, recall_columns=(), title: str = "Synthetic cross-scene benchmark") -> str:
    """The table: max F1 per column, plus recall at 100 % precision for `recall_columns`."""
    heads = []
    for col in bench["columns"]:
        heads.append((col, "max_f1", col))
        if col in recall_columns:
            heads.append((col, "recall_at_100_precision", f"{col} R@100%P"))
    lines = [f"**{title}** (max F1; R@100%P: recall at 100 % precision)", ""]
    lines.append("| Method | " + " | ".join(h[2] for h in heads) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * len(heads)) + "|")
    best = {}
    for col, key, _ in heads:
        values = [m[col][key] for m in bench["methods"].values() if col in m]
        best[(col, key)] = max(values) if values else None
    for name, per_col in bench["methods"].items():
        cells = []
        for col, key, _ in heads:
            if col not in per_col:
                cells.append("-")
                continue
            v = per_col[col][key]
            text = f"{v:.3f}"
            cells.append(f"**{text}**" if v == best[(col, key)] and v > 0 else text)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    counts = [
        f"{col}: {r['num_queries']} queries, {r['num_revisits']} revisits"
        for col, r in next(iter(bench["methods"].values()), {}).items()
    ]
    if counts:
        lines += ["", "; ".join(counts) + "."]
    short = shortfalls(bench)
    lines += [""]
    if short:
        lines.append("LCPR (fused) is not ahead on: " + "; ".join(short) + ".")
    elif PRIMARY in bench["methods"]:
        lines.append(
            "LCPR (fused) is ahead of each single branch and Scan Context on every column."
        )
    if "wall_time_s" in bench:
        lines.append(f"Wall time: {bench['wall_time_s'] / 60:.1f} min ({bench.get('phases', '')}).")
    return "\n".join(lines) + "\n"
