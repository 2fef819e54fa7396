"""A results directory: Parquet parts (pyarrow), one row per point and joint, read back as one table.

Each batch of finished points is appended at once to a journal (``journal-<id>.jsonl``, one JSON line
per batch, a single ``write`` on an O_APPEND descriptor: in the kernel when it returns, so a SIGKILL
loses nothing; a torn last line is a batch not recorded).  Every :data:`FLUSH_POINTS` points the
journal becomes one Parquet part, written to a temporary file and renamed to ``part-<id>.parquet`` (a
part is whole or absent) before the journal is removed.  One part per batch cost 5.7 ms a point (the
wide schema's Parquet metadata), over the 5 ms budget on its own; a journal line costs ~0.1 ms.
A rerun skips every key a part or journal holds, and first turns leftover journals into parts.
:func:`compact` merges the parts into one at the end of a sweep (rows a crash left twice, in a part
and a journal or in two parts, are read once).  Columns: docs/sweep.md.
"""

from __future__ import annotations

import glob
import json
import os
import uuid
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Set, Tuple

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from blfanbg_ros import __version__
from blfanbg_ros.core.schema import NODE_NAMES, load_schema
from blfanbg_ros.study.errors import ResultsError
from blfanbg_ros.study.points import Point, axis_column_value
from blfanbg_ros.study.run import OK, PointOutcome
from blfanbg_ros.study.spec import SweepSpec

PART_GLOB = "part-*.parquet"
JOURNAL_GLOB = "journal-*.jsonl"
FLUSH_POINTS = 1000   # points per Parquet part written from the journal during a sweep
# the columns that say how and when a row was made, not what was run or measured
BOOKKEEPING = ("sweep_run",)
_ARROW = {"double": pa.float64(), "double_array": pa.list_(pa.float64()), "string": pa.string(),
          "string_array": pa.list_(pa.string()), "integer": pa.int64(), "bool": pa.bool_()}


def param_column(node: str, name: str) -> str:
    """The results column of one parameter of one node block: ``sim.drive.reading``."""
    return f"{node}.{name}"


def results_schema(spec: SweepSpec, points: Sequence[Point]) -> pa.Schema:
    """The columns of a sweep's rows (fixed by the spec, so every part has the same ones)."""
    fields = [("key", pa.string()), ("point", pa.int64()), ("controller", pa.string()), ("duration_s", pa.float64()),
              ("joint", pa.string()), ("joint_index", pa.int64()), ("status", pa.string()), ("error", pa.string()),
              ("constraint_kept", pa.bool_()), ("point_constraint_kept", pa.bool_()),
              ("version", pa.string()), ("reading", pa.string()), ("base", pa.string()),
              ("spec_sha256", pa.string()), ("sweep_run", pa.string())]
    fields += [(m, pa.float64()) for m in spec.metrics]
    for a in spec.axes + (spec.random.axes if spec.random else ()):
        numeric = all(isinstance(axis_column_value(p.axes[a.label]), float) for p in points)
        fields.append((f"axis.{a.label}", pa.float64() if numeric else pa.string()))
    schema = load_schema()
    for node in NODE_NAMES:
        names = points[0].sim if node == "sim" else points[0].ctl
        fields += [(param_column(node, n), _ARROW[schema[n].type]) for n in names]
    return pa.schema(fields)


@dataclass(frozen=True)
class RowContext:
    spec: SweepSpec
    schema: pa.Schema
    sweep_run: str   # id of this invocation of the sweep


def rows_for(ctx: RowContext, point: Point, outcome: PointOutcome) -> List[Dict[str, Any]]:
    """One row per joint of a point, with its parameters in full."""
    joints = point.sim["joints"]
    per_joint = outcome.joints or [{} for _ in joints]
    kept = [None if outcome.status != OK else bool(j["min_margin_rad"] >= 0.0) for j in per_joint]
    point_kept = None if outcome.status != OK else all(kept)
    common = {"key": point.key, "point": point.index, "controller": point.controller, "duration_s": point.duration,
              "status": outcome.status, "error": outcome.error, "point_constraint_kept": point_kept,
              "version": __version__, "reading": point.sim["drive.reading"],
              "base": os.path.basename(ctx.spec.base), "spec_sha256": ctx.spec.sha256, "sweep_run": ctx.sweep_run}
    for k, v in point.axes.items():
        numeric = ctx.schema.field(f"axis.{k}").type == pa.float64()
        common[f"axis.{k}"] = axis_column_value(v) if numeric else json.dumps(v)
    common.update({param_column("sim", k): v for k, v in point.sim.items()})
    common.update({param_column("controller", k): v for k, v in point.ctl.items()})
    rows = []
    for i, name in enumerate(joints):
        row = dict(common, joint=name, joint_index=i, constraint_kept=kept[i])
        row.update({m: _float(per_joint[i].get(m)) for m in ctx.spec.metrics})
        rows.append(row)
    return rows


def _float(v: Any) -> Any:
    return None if v is None else float(v)


def write_part(out: str, rows: List[Dict[str, Any]], schema: pa.Schema) -> str:
    """Write rows as one new part, atomically (temporary file, then rename); return its path."""
    os.makedirs(out, exist_ok=True)
    name = f"part-{uuid.uuid4().hex}.parquet"
    tmp = os.path.join(out, f".tmp-{name}")
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), tmp)
    os.replace(tmp, os.path.join(out, name))
    return os.path.join(out, name)


def parts(out: str) -> List[str]:
    return sorted(glob.glob(os.path.join(out, PART_GLOB)))


def journals(out: str) -> List[str]:
    return sorted(glob.glob(os.path.join(out, JOURNAL_GLOB)))


def journal_rows(path: str) -> List[Dict[str, Any]]:
    """The rows of a journal's whole lines (a line without its newline was torn by a kill: not recorded)."""
    with open(path, "rb") as stream:
        data = stream.read()
    return [row for line in data.split(b"\n")[:-1] for row in json.loads(line)]


class Journal:
    """Finished points' rows, appended batch by batch; every ``flush_points`` points (and at :meth:`close`)
    they go to one Parquet part and a new journal starts."""

    def __init__(self, out: str, schema: pa.Schema, flush_points: int = FLUSH_POINTS) -> None:
        self.out, self.schema, self.flush_points = out, schema, flush_points
        self.fd, self.path, self.rows, self.points = -1, "", [], 0

    def append(self, rows: List[Dict[str, Any]], points: int) -> None:
        if self.fd < 0:
            os.makedirs(self.out, exist_ok=True)
            self.path = os.path.join(self.out, f"journal-{uuid.uuid4().hex}.jsonl")
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_EXCL, 0o644)
        os.write(self.fd, (json.dumps(rows) + "\n").encode("utf-8"))  # one write: a line is whole or torn
        self.rows += rows
        self.points += points
        if self.points >= self.flush_points:
            self.flush()

    def flush(self) -> None:
        if self.fd < 0:
            return
        if self.rows:
            write_part(self.out, self.rows, self.schema)  # the part is in place before the journal goes
        os.close(self.fd)
        os.remove(self.path)
        self.fd, self.path, self.rows, self.points = -1, "", [], 0

    close = flush


def _journal_table(rows: List[Dict[str, Any]], schema: Optional[pa.Schema]) -> pa.Table:
    """Journal rows as a table: with ``schema`` if they have exactly its columns (the sweep that wrote them had
    this spec's), else with the types the values give (a sweep of another spec wrote them)."""
    if schema is not None and all(set(r) == set(schema.names) for r in rows):
        return pa.Table.from_pylist(rows, schema=schema)
    return pa.Table.from_pylist(rows)


def recover_journals(out: str, schema: pa.Schema) -> None:
    """Turn the journals a killed sweep left into parts (each part before its journal goes)."""
    for path in journals(out):
        rows = journal_rows(path)
        if rows:
            table = _journal_table(rows, schema)
            write_part(out, rows, table.schema)
        os.remove(path)


def check_results_dir(name: str, out: str) -> None:
    if os.path.exists(out) and not os.path.isdir(out):
        raise ResultsError(f"{name}: {out} is not a directory, rule: a sweep's results directory")


def done_keys(out: str) -> Set[str]:
    """The keys of every point the directory holds (finished, failed or non-finite)."""
    check_results_dir("--out", out)
    tables, journal = _read_all(out, lambda path: pq.read_table(path, columns=["key"]))
    keys: Set[str] = {row["key"] for row in journal}
    for t in tables:
        keys.update(t.column("key").to_pylist())
    return keys


def _read_all(out: str, read_part) -> Tuple[List[pa.Table], List[Dict[str, Any]]]:
    """Every part (by ``read_part``) and every journal row.  A sweep running in the directory may meanwhile turn
    a journal into a part (the part first) or compact the parts (the new one first): a file gone under the
    reader means the listing is stale, so it is listed and read again; journals before parts, so a row is
    never missed (it may be read twice: readers take each key and joint once)."""
    while True:
        try:
            rows = [row for path in journals(out) for row in journal_rows(path)]
            return [read_part(path) for path in parts(out)], rows
        except FileNotFoundError:
            continue


def read_results(out: str) -> pa.Table:
    """Every row of a results directory as one table, each (key, joint) once, ordered by point and joint."""
    check_results_dir("RESULTS", out)
    tables, journal = _read_all(out, pq.read_table)
    if journal:  # a sweep running, or killed: its batches not yet in a part
        tables.append(_journal_table(journal, tables[0].schema if tables else None))
    if not tables:
        problem = "does not exist" if not os.path.exists(out) else "holds no part-*.parquet"
        raise ResultsError(f"RESULTS: {out} {problem}, rule: a directory written by blfanbg sweep")
    table = pa.concat_tables(tables, promote_options="default")
    first: Dict[tuple, int] = {}
    for i, k in enumerate(zip(table.column("key").to_pylist(), table.column("joint_index").to_pylist())):
        first.setdefault(k, i)
    table = table.take(sorted(first.values()))
    return table.take(pc.sort_indices(table, [("point", "ascending"), ("key", "ascending"),
                                              ("joint_index", "ascending")]))


def compact(out: str) -> None:
    """Merge the parts into one (written before the old ones are removed, so a crash loses nothing)."""
    old = parts(out)
    if len(old) <= 1:
        return
    table = read_results(out)
    name = f"part-{uuid.uuid4().hex}.parquet"
    tmp = os.path.join(out, f".tmp-{name}")
    pq.write_table(table, tmp)
    os.replace(tmp, os.path.join(out, name))
    for path in old:
        os.remove(path)


def remove_temporaries(out: str) -> None:
    """Parts a killed sweep left half-written (never renamed in, so never counted)."""
    for path in glob.glob(os.path.join(out, ".tmp-part-*.parquet")):
        os.remove(path)
