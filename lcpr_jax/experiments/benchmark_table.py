"""The cross-scene table: evaluate() results over several evaluation towns per challenge
merged into one Markdown table laid out like the paper's Tables I-III (methods as rows,
challenges as columns), each cell the mean over the column's towns with its spread.

Ranking rule: a row is "behind" another on a column only where the gap between their means
exceeds the spread, the larger of the two rows' standard deviations over the towns
(sample standard deviation; 0 with one town). Smaller gaps are "within the spread".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation.report import descriptor_branches_lines, whitening_lines
from lcpr_jax.evaluation.row_names import BRANCH_LABELS, SCAN_CONTEXT, TINY_IMAGES, UNTRAINED
from lcpr_jax.retrieval.whitening import WHITENED_ROW

PRIMARY = "LCPR"
# evaluate()'s row of a network's descriptor PCA-whitened (retrieval/whitening.py).
WHITENED = PRIMARY + WHITENED_ROW
# Rows of LCPR's own checkpoint (row_name of "LCPR image branch" etc.).
OWN_BRANCHES = tuple(BRANCH_LABELS.values())
METRICS = ("max_f1", "recall_at_100_precision", "recall@1")
EPS = 1e-9  # means equal up to rounding count as equal ("at least")


@dataclass(frozen=True)
class Column:
    """One challenge over several towns: each town is `(sequence,)` for the `loop` protocol,
    `(database, queries)` for `split`."""

    name: str
    protocol: str
    towns: tuple[tuple[str, ...], ...]

    @property
    def sequences(self) -> tuple[str, ...]:
        """Every sequence of the column, town after town (database before queries)."""
        return tuple(s for town in self.towns for s in town)

    @staticmethod
    def result_key(town: tuple[str, ...]) -> str:
        """The set name evaluate() gives a town (the loop or the query sequence)."""
        return town[-1]


def parse_columns(specs) -> list[Column]:
    """`config.benchmark.columns` ((name, protocol, towns), ...) -> checked Columns. A town is
    a tuple of sequence names; `(name, protocol, (seq, ...))` with names instead of towns is
    one town."""
    out = []
    for spec in specs:
        name, protocol, towns = str(spec[0]), spec[1], spec[2]
        if towns and all(isinstance(t, str) for t in towns):
            towns = (tuple(towns),)
        towns = tuple(tuple(str(s) for s in town) for town in towns)
        want = {"loop": 1, "split": 2}.get(protocol)
        bad = [t for t in towns if len(t) != want]
        if want is None or bad or not towns:
            raise ConfigError(
                f"benchmark column {name!r}: protocol {protocol!r} with towns {towns}, "
                "expected 'loop' with one sequence a town or 'split' with a database and a "
                "query a town, and at least one town"
            )
        out.append(Column(name, protocol, towns))
    return out


def row_name(method: str) -> str:
    """evaluate()'s method name -> the table's row name ("LCPR image branch" -> "image
    branch", "LCPR (untrained)" -> "untrained"); "LCPR + verification" and other rows keep
    their names (a bare "+ verification" would not say whose search it verifies)."""
    if method.startswith(PRIMARY + " ") and not method.startswith(PRIMARY + " + "):
        return method[len(PRIMARY) + 1 :].strip("()")
    return method


def spread(values) -> float:
    """Sample standard deviation (ddof 1) of `values`; 0 for a single value."""
    v = np.asarray(values, np.float64)
    return float(v.std(ddof=1)) if len(v) > 1 else 0.0


def summarise(per_town: list[dict]) -> dict:
    """One cell from the per-town metric dicts: mean, std, min, max of each metric, summed
    query and revisit counts, and the per-town values under "towns"."""
    out: dict = {"towns": per_town, "num_towns": len(per_town)}
    for key in METRICS:
        v = [t[key] for t in per_town]
        out[key] = float(np.mean(v))
        out[f"{key}_std"] = spread(v)
        out[f"{key}_min"] = float(np.min(v))
        out[f"{key}_max"] = float(np.max(v))
    out["num_queries"] = int(sum(t["num_queries"] for t in per_town))
    out["num_revisits"] = int(sum(t["num_revisits"] for t in per_town))
    return out


def merge(columns: list[Column], results: dict[str, list[dict]]) -> dict:
    """One benchmark dict from evaluate() results.

    Args:
      columns: the table columns.
      results: {column name: [results dict of the evaluate() call that scored each town,
        in the column's town order]} (one dict may serve several towns).
    Returns:
      {"columns": [names], "towns": {column: [town sequences]}, "methods": {row: {column:
      summarise(...)}}}; rows in the order they first appear. A row missing on some town of
      a column has no cell there (every cell is over the same towns).
    """
    methods: dict[str, dict] = {}
    for col in columns:
        per_town = results[col.name]
        if len(per_town) != len(col.towns):
            raise ConfigError(
                f"benchmark column {col.name!r}: {len(per_town)} results for {len(col.towns)} towns"
            )
        names = list(dict.fromkeys(m for res in per_town for m in res["methods"]))
        for method in names:
            cells = []
            for town, res in zip(col.towns, per_town, strict=True):
                r = res["methods"].get(method, {}).get(Column.result_key(town))
                if r is None:
                    break
                cells.append(
                    {
                        "sequence": Column.result_key(town),
                        "max_f1": float(r["max_f1"]),
                        "recall_at_100_precision": float(r["recall_at_100_precision"]),
                        "recall@1": float(r["recall_at"].get("1", float("nan"))),
                        "num_queries": int(r["num_queries"]),
                        "num_revisits": int(r["num_revisits"]),
                    }
                )
            else:
                methods.setdefault(row_name(method), {})[col.name] = summarise(cells)
    return {
        "columns": [c.name for c in columns],
        "towns": {c.name: [list(t) for t in c.towns] for c in columns},
        "methods": methods,
    }


def pool(benches: dict[str, dict]) -> dict:
    """One benchmark dict from several of the same columns and towns (the same command
    with other training seeds, say): every cell over all their towns, each town's
    sequence named "<label>/<sequence>", so the spread holds the training runs' spread too.
    A cell identical in every run (a row that is not trained) is taken from the first once.

    Args:
      benches: {label: benchmark dict (benchmark.json)}; rows and cells missing from one
        of them are left out (every cell is over the same runs).
    """
    if not benches:
        raise ConfigError("pool: no benchmark to pool")
    labels = list(benches)
    first = benches[labels[0]]
    for label in labels[1:]:
        b = benches[label]
        if b["columns"] != first["columns"] or b["towns"] != first["towns"]:
            raise ConfigError(
                f"pool: benchmark {label!r} has other columns or towns than {labels[0]!r}"
            )
    methods: dict[str, dict] = {}
    for row in first["methods"]:
        for col in first["columns"]:
            if any(col not in b["methods"].get(row, {}) for b in benches.values()):
                continue
            runs = {label: b["methods"][row][col]["towns"] for label, b in benches.items()}
            if all(towns == runs[labels[0]] for towns in runs.values()):
                # A row no training run changes (Scan Context) has the same towns in every
                # run: counted once, its spread stays the towns' instead of shrinking by copies.
                runs = {labels[0]: runs[labels[0]]}
            cells = [
                {**t, "sequence": f"{label}/{t['sequence']}"}
                for label, towns in runs.items()
                for t in towns
            ]
            methods.setdefault(row, {})[col] = summarise(cells)
    return {"columns": first["columns"], "towns": first["towns"], "methods": methods}


def _rivals(methods: dict) -> list[str]:
    # "+ verification" / "+ sequence" rows post-process a search, they are not rivals.
    return [r for r in methods if r != PRIMARY and "+ " not in r]


def compare(bench: dict, key: str = "max_f1") -> list[dict]:
    """LCPR against every rival row on every column: dicts {"column", "row", "ours",
    "theirs", "gap" (theirs - ours), "spread", "verdict"}, verdict "behind" (LCPR's mean is
    lower by more than the spread), "ahead" (higher by more) or "within"."""
    methods = bench["methods"]
    out = []
    for col in bench["columns"]:
        ours = methods.get(PRIMARY, {}).get(col)
        if ours is None:
            continue
        for row in _rivals(methods):
            other = methods[row].get(col)
            if other is None:
                continue
            gap = other[key] - ours[key]
            s = max(ours.get(f"{key}_std", 0.0), other.get(f"{key}_std", 0.0))
            verdict = "behind" if gap > s + EPS else "ahead" if -gap > s + EPS else "within"
            out.append(
                {"column": col, "row": row, "ours": ours[key], "theirs": other[key],
                 "gap": gap, "spread": s, "verdict": verdict}
            )  # fmt: skip
    return out


def shortfalls(bench: dict) -> list[str]:
    """Where LCPR (fused) is behind another row by more than the spread:
    "column: row x (LCPR y, spread s)" lines."""
    return [
        f"{c['column']}: {c['row']} {c['theirs']:.3f} "
        f"(LCPR {c['ours']:.3f}, spread {c['spread']:.3f})"
        for c in compare(bench)
        if c["verdict"] == "behind"
    ]


def learned_baselines(bench: dict) -> list[str]:
    """Rows trained on their own (not LCPR's branches, the untrained network, the
    handcrafted rows or post-processing rows)."""
    skip = {*OWN_BRANCHES, UNTRAINED, SCAN_CONTEXT, TINY_IMAGES}
    return [r for r in _rivals(bench["methods"]) if r not in skip]


def _at_least_own(methods: dict, cols, mine: str, rows, claim: str) -> str:
    """`claim`: met, or not met with each column where one of `rows` (those in the table)
    has a higher mean max F1 than row `mine`."""
    ours = methods[mine]
    misses = [
        f"{c} ({r} {methods[r][c]['max_f1']:.3f} > {ours[c]['max_f1']:.3f})"
        for c in cols
        for r in rows
        if r in methods
        and c in ours
        and c in methods[r]
        and methods[r][c]["max_f1"] > ours[c]["max_f1"] + EPS
    ]
    return f"{claim}: " + ("met" if not misses else "not met: " + "; ".join(misses))


def targets(bench: dict) -> list[str]:
    """Issue 15's targets on the means (not the spread rule): the fused descriptor at least
    each of its own branches and the untrained network on every column; at least every
    learned baseline on at least 4 of 5 columns (all but one in general); and where the table
    has "LCPR + whitening", that row against its branches' and each baseline's "+ whitening"
    rows alike."""
    methods = bench["methods"]
    if PRIMARY not in methods:
        return []
    cols = bench["columns"]
    ours = methods[PRIMARY]
    lines = [
        _at_least_own(
            methods, cols, PRIMARY, (*OWN_BRANCHES, UNTRAINED),
            "fused mean >= each own branch and the untrained network on every column",
        )
    ]  # fmt: skip
    # Whitened against whitened branches (eval.whiten_branches), where the table has them.
    white_own = [r + WHITENED_ROW for r in OWN_BRANCHES if r + WHITENED_ROW in methods]
    if WHITENED in methods and white_own:
        lines.append(
            _at_least_own(
                methods, cols, WHITENED, white_own,
                f"{WHITENED} mean >= each own branch + whitening on every column",
            )
        )  # fmt: skip
    need = max(len(cols) - 1, 1)

    def against(mine: str, ours: dict, row: str) -> str:
        shared = [c for c in cols if c in ours and c in methods[row]]
        wins = [c for c in shared if ours[c]["max_f1"] + EPS >= methods[row][c]["max_f1"]]
        verdict = "met" if len(wins) >= need else "not met"
        return f"{mine} mean >= {row} on {len(wins)} of {len(shared)} columns: {verdict}"

    baselines = learned_baselines(bench)
    lines += [against("fused", ours, row) for row in baselines]
    # Whitened against whitened: the same post-processing on both sides (evaluate() fits
    # each network row's own whitening when eval.whiten_power is set).
    if WHITENED in methods:
        lines += [
            against(WHITENED, methods[WHITENED], row + WHITENED_ROW)
            for row in baselines
            if row + WHITENED_ROW in methods
        ]
    return lines


def _cell(per_col: dict, col: str, key: str) -> tuple[str, float | None]:
    if col not in per_col:
        return "-", None
    c = per_col[col]
    v = c[key]
    if math.isnan(v):
        return "nan", None
    return f"{v:.3f} ± {c.get(f'{key}_std', 0.0):.3f}", v


def _bold_if(text: str, bold: bool) -> str:
    return f"**{text}**" if bold else text


def column_mean(per_col: dict, columns, key: str = "max_f1") -> float | None:
    """The mean over `columns` of a row's cell means (`per_col`: {column: cell}), the one
    number the benchmark's rows are ranked by; None when the row lacks a column or a value."""
    values = [per_col[c][key] for c in columns if c in per_col]
    if len(values) != len(columns) or any(math.isnan(v) for v in values):
        return None
    return float(np.mean(values))


def markdown(bench: dict, recall_columns=(), title: str = "Synthetic cross-scene benchmark") -> str:
    """The table: mean ± std over the towns of max F1 per column, plus recall at 100 %
    precision for `recall_columns`, and the mean of the columns' max F1; a min-max table,
    the counts, the budget and the note."""
    heads = []
    for col in bench["columns"]:
        heads.append((col, "max_f1", col))
        if col in recall_columns:
            heads.append((col, "recall_at_100_precision", f"{col} R@100%P"))
    methods = bench["methods"]
    lines = [
        f"**{title}** (max F1, mean ± std over the evaluation towns of each column; "
        "R@100%P: recall at 100 % precision; mean: of the columns' max F1)",
        "",
        "| Method | " + " | ".join(h[2] for h in heads) + " | mean |",
        "|" + "|".join([":---"] + ["---:"] * (len(heads) + 1)) + "|",
    ]
    means = {name: column_mean(per_col, bench["columns"]) for name, per_col in methods.items()}
    best_mean = max((v for v in means.values() if v is not None), default=None)
    best = {}
    for col, key, _ in heads:
        values = [m[col][key] for m in methods.values() if col in m and not math.isnan(m[col][key])]
        best[(col, key)] = max(values) if values else None
    for name, per_col in methods.items():
        cells = []
        for col, key, _ in heads:
            text, v = _cell(per_col, col, key)
            cells.append(_bold_if(text, v is not None and v == best[(col, key)] and v > 0))
        mean = means[name]
        cells.append("-" if mean is None else _bold_if(f"{mean:.3f}", mean == best_mean))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Min - max over the towns (max F1):", ""]
    lines.append("| Method | " + " | ".join(bench["columns"]) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * len(bench["columns"])) + "|")
    for name, per_col in methods.items():
        cells = [
            f"{per_col[c]['max_f1_min']:.3f} - {per_col[c]['max_f1_max']:.3f}"
            if c in per_col
            else "-"
            for c in bench["columns"]
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    first = methods.get(PRIMARY) or next(iter(methods.values()), {})
    counts = [
        f"{col}: {r['num_towns']} towns ({', '.join(t['sequence'] for t in r['towns'])}), "
        f"{r['num_queries']} queries, {r['num_revisits']} revisits"
        for col, r in first.items()
    ]
    lines += [""]
    if counts:
        lines += ["; ".join(counts) + ".", ""]
    if bench.get("budget"):
        lines += [bench["budget"], ""]
    if bench.get("descriptor_branches"):
        lines += [*descriptor_branches_lines(bench["descriptor_branches"]), ""]
    # {run: {whitened row: power record}}, run "" in a benchmark of one run.
    for run, powers in (bench.get("whitening_powers") or {}).items():
        lines += [f"{run}: {line}" if run else line for line in whitening_lines(powers)] + [""]
    comps = compare(bench)
    behind = [c for c in comps if c["verdict"] == "behind"]
    within = [c for c in comps if c["verdict"] == "within"]
    rule = "(a gap larger than the larger std of the two rows)"
    if behind:
        lines.append(f"LCPR (fused) is behind {rule} on: " + "; ".join(shortfalls(bench)) + ".")
    elif PRIMARY in methods:
        lines.append(f"LCPR (fused) is behind no row on any column {rule}.")
    if within:
        text = "; ".join(
            f"{c['column']}: {c['row']} ({round(c['gap'], 3) + 0.0:+.3f})" for c in within
        )
        lines.append(f"Within the spread, no ranking (gap rival - LCPR): {text}.")
    ahead = [c for c in comps if c["verdict"] == "ahead"]
    if ahead:
        text = "; ".join(f"{c['column']}: {c['row']}" for c in ahead)
        lines.append(f"LCPR ahead by more than the spread: {text}.")
    for line in targets(bench):
        lines.append(f"Target: {line}.")
    if "wall_time_s" in bench:
        lines.append(f"Wall time: {bench['wall_time_s'] / 60:.1f} min ({bench.get('phases', '')}).")
    return "\n".join(lines) + "\n"
