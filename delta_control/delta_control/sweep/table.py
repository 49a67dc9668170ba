"""A sweep's files: the journal of finished points, the table (CSV + JSON), the timings.

In the output directory:

* ``spec.json``: the sweep's definition (what ``--resume`` checks against);
* ``points.jsonl``: one line per finished point, appended (and flushed to disk) the moment it
  finishes, in completion order: what survives Ctrl-C or a crash and what ``--resume`` reads;
* ``sweep.csv``, ``sweep.json``: the table, one row per point **in index order**: the varied
  values, ``status`` and ``reason``, the costs (``cost.*``) and every metric ``delta run``
  prints (nested values flattened as ``name.key`` / ``name.0``); floats written exactly
  (shortest round-trip form). Nothing measured on the wall clock is in it, so the same sweep
  gives byte-identical tables whichever workers ran it;
* ``timing.csv``: per point the worker, the wall time and (MPC) the solve-time statistics.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

from delta_control.sweep.point import finite_or_none
from delta_control.sweep.variables import SweepSpec
from delta_description.errors import ParameterError

SPEC_FILE = "spec.json"
JOURNAL_FILE = "points.jsonl"
CSV_FILE = "sweep.csv"
JSON_FILE = "sweep.json"
TIMING_FILE = "timing.csv"


class Journal:
    """Append-only record of finished points (one JSON object per line)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def read(self) -> dict[int, dict[str, Any]]:
        """Finished points by index; a torn last line (a crash mid-write) is ignored."""
        if not self.path.exists():
            return {}
        lines = self.path.read_text(encoding="utf-8").splitlines()
        out: dict[int, dict[str, Any]] = {}
        for n, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                if n == len(lines) - 1:
                    break
                raise ParameterError(f"{self.path}: line {n + 1} is not a JSON record; the journal is "
                                     "damaged") from None
            out[int(row["index"])] = row
        return out

    def append(self, row: dict[str, Any]) -> None:
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(finite_or_none(row), allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


def flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """Nested dicts/lists -> ``prefix.key`` / ``prefix.0`` columns."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            flatten(f"{prefix}.{i}", v, out)
    else:
        out[prefix] = value


def table_rows(spec: SweepSpec, values: list[dict[str, Any]], done: dict[int, dict[str, Any]]
               ) -> list[dict[str, Any]]:
    """One flat row per finished point, in index order."""
    show_delay = "delay_s" in spec.names or "delay_s" in dict(spec.fixed)
    rows = []
    for i in sorted(done):
        r = done[i]
        row: dict[str, Any] = {"index": i, **values[i]}
        if show_delay:
            row["delay_steps"] = r.get("config", {}).get("delay_steps")
        row["status"] = r["status"]
        row["reason"] = r["reason"]
        flatten("cost", r.get("costs", {}), row)
        flatten("", r.get("metrics", {}), row)
        rows.append(row)
    return rows


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    return list(cols)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_table(out_dir: Path, spec: SweepSpec, done: dict[int, dict[str, Any]], total: int) -> tuple[Path, Path]:
    """Write ``sweep.csv``, ``sweep.json`` (and ``timing.csv``) from the finished points."""
    values = spec.point_values()
    rows = table_rows(spec, values, done)
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])
    csv_path = out_dir / CSV_FILE
    csv_path.write_text(buf.getvalue(), encoding="utf-8")
    points = [{"index": i, "values": values[i], "status": done[i]["status"], "reason": done[i]["reason"],
               "config": done[i].get("config", {}), "costs": done[i].get("costs", {}),
               "metrics": done[i].get("metrics", {})} for i in sorted(done)]
    doc = {"spec": spec.to_dict(), "points_total": total, "points_done": len(done),
           "complete": len(done) == total, "points": points}
    json_path = out_dir / JSON_FILE
    json_path.write_text(json.dumps(finite_or_none(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    tbuf = io.StringIO()
    tw = csv.writer(tbuf, lineterminator="\n")
    tw.writerow(["index", "worker", "wall_s", "solve_time_ms.mean", "solve_time_ms.p99", "solve_time_ms.max"])
    for i in sorted(done):
        t = done[i].get("timing", {})
        st = t.get("solve_time_ms") or {}
        tw.writerow([i, t.get("worker", ""), _cell(t.get("wall_s")), _cell(st.get("mean")), _cell(st.get("p99")),
                     _cell(st.get("max"))])
    (out_dir / TIMING_FILE).write_text(tbuf.getvalue(), encoding="utf-8")
    return csv_path, json_path


def read_table(path: Path) -> list[dict[str, str]]:
    """The rows of a ``sweep.csv`` (strings)."""
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


__all__ = ["CSV_FILE", "JOURNAL_FILE", "JSON_FILE", "Journal", "SPEC_FILE", "TIMING_FILE", "flatten", "read_table",
           "table_rows", "write_table"]
