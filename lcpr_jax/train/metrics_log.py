"""Training metrics to `workdir/metrics.jsonl` and, when installed, TensorBoard event files."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from lcpr_jax.errors import DataError

METRICS_FILE = "metrics.jsonl"


def _summary_writer(logdir: Path):
    """A TensorBoard writer from tensorboardX or torch, or None when neither can write."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        try:
            from torch.utils.tensorboard import SummaryWriter  # needs the tensorboard package
        except ImportError:
            return None
    return SummaryWriter(str(logdir))


def read_metrics(workdir: str | os.PathLike) -> list[dict]:
    """All records of `workdir/metrics.jsonl` ([] without one; read_metrics_file)."""
    path = Path(workdir) / METRICS_FILE
    return read_metrics_file(path) if path.is_file() else []


def read_metrics_file(path: Path) -> list[dict]:
    """Records of a metrics.jsonl; a torn last line (a run killed mid-write) is skipped,
    any other line that is not a record MetricsLog writes is a DataError naming the file
    and line (a resumed run would rewrite the file without it)."""
    records = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"{path}: unreadable ({err})") from None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as err:
            if number == len(lines):
                break
            raise DataError(f"{path}: line {number} is not JSON ({err.msg})") from err
        records.append(_checked_record(record, path, number))
    return records


def _checked_record(record, path: Path, number: int) -> dict:
    """`record` when it is a JSON object with a numeric "step" (what MetricsLog writes),
    else DataError naming the file and line."""
    if not isinstance(record, dict):
        raise DataError(
            f"{path}: line {number} is a JSON {type(record).__name__}, expected an object "
            'with a "step"'
        )
    step = record.get("step")
    if isinstance(step, bool) or not isinstance(step, (int, float)):
        raise DataError(f'{path}: line {number} has no numeric "step" ({record.get("step")!r})')
    return record


class MetricsLog:
    """Appends one JSON object per logged step; on resume, drops records past `resume_step`
    (they came from steps the killed run did after its last checkpoint and will be redone).
    """

    def __init__(self, workdir: str | os.PathLike, resume_step: int = 0, tensorboard: bool = True):
        self.path = Path(workdir) / METRICS_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        kept = [r for r in read_metrics(workdir) if r.get("step", 0) <= resume_step]
        tmp = self.path.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
        tmp.replace(self.path)
        self._file = self.path.open("a")
        self._tb = _summary_writer(self.path.parent / "tensorboard") if tensorboard else None

    def write(self, step: int, values: dict) -> None:
        record = {"step": int(step)}
        for key, value in values.items():
            value = float(value) if not isinstance(value, str) else value
            # JSON has no NaN/inf; keep the record parseable and say what it was.
            record[key] = value if isinstance(value, str) or math.isfinite(value) else str(value)
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()
        if self._tb is not None:
            for key, value in record.items():
                if key != "step" and isinstance(value, float):
                    self._tb.add_scalar(key, value, int(step))
            self._tb.flush()

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()
