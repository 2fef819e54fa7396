"""A sweep spec (YAML): base params file, axes, controllers, duration, metrics.  See docs/sweep.md.

Every field is checked here for form; :mod:`blfanbg_ros.study.points` then checks every point
against the parameter schema.  A broken field is a one-line :class:`SpecError`:
``sweep.yaml: axes[0].grid.num: value is 0, rule: an integer >= 1``.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import yaml

from blfanbg_ros.core.metrics import JointMetrics
from blfanbg_ros.core.schema import ConfigFileError, load_schema, read_yaml_file
from blfanbg_ros.study.errors import SpecError

METRICS = tuple(f for f in JointMetrics.__dataclass_fields__ if f != "name")
NODES = ("sim", "controller", "both")
MODES = ("set", "scale")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice")
TOP_KEYS = ("base", "controllers", "duration", "metrics", "axes", "random")
AXIS_KEYS = ("param", "name", "node", "mode", "values", "grid", "per_joint") + DISTRIBUTIONS


@dataclass(frozen=True)
class Axis:
    """One swept quantity: its values (a grid or list), or a distribution to draw from."""
    label: str                  # column name in the results: axis.<label>
    params: Tuple[str, ...]     # schema parameters that take the value
    node: str                   # sim, controller or both (every block of the two that carries the parameter)
    mode: str                   # set: the value is the parameter; scale: it multiplies the base file's value
    values: Tuple[Any, ...] = ()              # grid or list axes
    distribution: Optional[Tuple[str, Tuple[Any, ...]]] = None  # random axes: (kind, arguments)
    per_joint: bool = False     # random axes on per-joint arrays: one draw per joint (else one for all)


@dataclass(frozen=True)
class RandomDraws:
    draws: int
    seed: int
    axes: Tuple[Axis, ...]


@dataclass(frozen=True)
class SweepSpec:
    path: str
    sha256: str                 # of the spec file's bytes
    base: str                   # absolute path of the base params file
    controllers: Tuple[Optional[str], ...]  # controller.type values; (None,) keeps the base file's
    duration: float             # s, each run
    metrics: Tuple[str, ...]    # JointMetrics fields kept
    axes: Tuple[Axis, ...]      # Cartesian product, first axis outermost
    random: Optional[RandomDraws]

    def grid_size(self) -> int:
        size = len(self.controllers) * (self.random.draws if self.random else 1)
        for a in self.axes:
            size *= len(a.values)
        return size


class _Fields:
    """Checks on one spec file's fields, each failing as ``path: field: detail, rule: rule``."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, field: str, detail: str, rule: str) -> SpecError:
        return SpecError(f"{self.path}: {field}: {detail}, rule: {rule}")

    def mapping(self, field: str, value: Any, allowed: Tuple[str, ...]) -> Dict[str, Any]:
        if not isinstance(value, dict):
            if not field:  # the file itself: empty, or a list
                raise self.fail("spec", "is empty" if value is None else f"is {_show(value)}",
                                f"a mapping of {', '.join(allowed)}")
            raise self.fail(field, f"is {_show(value)}", "must be a mapping")
        for key in value:
            if key not in allowed:
                raise self.fail(f"{field}.{key}" if field else str(key), "unknown key",
                                f"one of {', '.join(allowed)}")
        return value

    def number(self, field: str, value: Any, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(field, f"is {_show(value)}", "must be a finite number")
        if positive and not value > 0:
            raise self.fail(field, f"value is {value}", "must be > 0")
        return float(value)

    def integer(self, field: str, value: Any, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(field, f"value is {_show(value)}", f"an integer >= {low}")
        return value

    def items(self, field: str, value: Any) -> List[Any]:
        if not isinstance(value, list) or not value:
            raise self.fail(field, f"is {_show(value)}", "must be a non-empty list")
        return value


def _show(value: Any) -> str:
    return "missing" if value is None else repr(value)


def _grid(f: _Fields, field: str, raw: Any) -> Tuple[float, ...]:
    g = f.mapping(field, raw, ("start", "stop", "num", "scale"))
    start, stop = (f.number(f"{field}.{k}", g.get(k)) for k in ("start", "stop"))
    num = f.integer(f"{field}.num", g.get("num"), 1)
    scale = g.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise f.fail(f"{field}.scale", f"value is {scale!r}", "one of linear, log")
    if scale == "log":
        if not (start > 0 and stop > 0):
            raise f.fail(f"{field}.start", f"start {start}, stop {stop}", "a log grid needs start > 0 and stop > 0")
        values = np.geomspace(start, stop, num)
    else:
        values = np.linspace(start, stop, num)
    return tuple(float(v) for v in values)


def _distribution(f: _Fields, field: str, kind: str, raw: Any) -> Tuple[str, Tuple[Any, ...]]:
    args = f.items(field, raw)
    if kind == "choice":
        return kind, tuple(args)
    if len(args) != 2:
        raise f.fail(field, f"has {len(args)} entries", f"{kind} takes [{'mean, std' if kind == 'normal' else 'low, high'}]")
    a, b = (f.number(f"{field}[{i}]", v) for i, v in enumerate(args))
    if kind == "normal" and not b >= 0:
        raise f.fail(f"{field}[1]", f"value is {b}", "the standard deviation must be >= 0")
    if kind != "normal" and not a < b:
        raise f.fail(field, f"low {a}, high {b}", "low < high")
    if kind == "loguniform" and not a > 0:
        raise f.fail(f"{field}[0]", f"value is {a}", "loguniform needs low > 0")
    return kind, (a, b)


def _axis(f: _Fields, field: str, raw: Any, random: bool) -> Axis:
    a = f.mapping(field, raw, AXIS_KEYS)
    params = a.get("param")
    names = [params] if isinstance(params, str) else params
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise f.fail(f"{field}.param", f"is {_show(params)}", "a schema parameter name or a list of them")
    schema = load_schema()
    for n in names:
        if n not in schema:
            raise f.fail(f"{field}.param", f"{n!r} is not a parameter", "a name from core/params_schema.yaml "
                         "(docs/parameters.md)")
        if schema[n].scope != "scenario":
            raise f.fail(f"{field}.param", f"{n} is a node option", "only scenario parameters change a run")
    label = a.get("name", names[0] if len(names) == 1 else None)
    if not isinstance(label, str) or not label:
        raise f.fail(f"{field}.name", f"is {_show(label)}", "an axis over several parameters needs a name")
    node = a.get("node", "both")
    if node not in NODES:
        raise f.fail(f"{field}.node", f"value is {node!r}", f"one of {', '.join(NODES)}")
    for n in names:
        if node != "both" and node not in schema[n].nodes:
            raise f.fail(f"{field}.node", f"{n} is not a {node} parameter",
                         f"a node block that carries it ({', '.join(schema[n].nodes)}, or both)")
    mode = a.get("mode", "set")
    if mode not in MODES:
        raise f.fail(f"{field}.mode", f"value is {mode!r}", f"one of {', '.join(MODES)}")
    if mode == "scale":
        for n in names:
            if schema[n].type not in ("double", "double_array"):
                raise f.fail(f"{field}.mode", f"{n} is {schema[n].type}", "scale needs double or double_array")
    kinds = [k for k in ("values", "grid") + DISTRIBUTIONS if k in a]
    allowed = DISTRIBUTIONS if random else ("values", "grid")
    if len(kinds) != 1 or kinds[0] not in allowed:
        raise f.fail(field, f"has {' and '.join(kinds)}" if kinds else f"has none of {', '.join(allowed)}",
                     f"exactly one of {', '.join(allowed)}" + (" (random axes draw; grids go under axes)" if random
                                                              else " (draws go under random.axes)"))
    kind = kinds[0]
    per_joint = a.get("per_joint", False)
    if not isinstance(per_joint, bool) or (per_joint and not random):
        raise f.fail(f"{field}.per_joint", f"value is {per_joint!r}", "true or false, on random axes only")
    if kind in ("grid",) + DISTRIBUTIONS[:3]:
        for n in names:
            if schema[n].type not in ("double", "double_array"):
                raise f.fail(f"{field}.{kind}", f"{n} is {schema[n].type}", f"{kind} needs double or double_array "
                             "(use values or choice)")
    if kind == "values":
        return Axis(label, tuple(names), node, mode, values=tuple(f.items(f"{field}.values", a["values"])))
    if kind == "grid":
        return Axis(label, tuple(names), node, mode, values=_grid(f, f"{field}.grid", a["grid"]))
    return Axis(label, tuple(names), node, mode, distribution=_distribution(f, f"{field}.{kind}", kind, a[kind]),
                per_joint=per_joint)


def _resolved_base(spec_path: str, base: str) -> str:
    """A spec's ``base`` as an absolute path: relative to the spec file's folder."""
    return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(spec_path)), base))


def load_spec(path: str) -> SweepSpec:
    """Read and check a spec file (form only; the points are checked by ``points.expand``)."""
    try:
        doc = read_yaml_file(path)
    except ConfigFileError as exc:
        raise SpecError(str(exc)) from None
    with open(path, "rb") as stream:
        digest = hashlib.sha256(stream.read()).hexdigest()
    f = _Fields(path)
    doc = f.mapping("", doc, TOP_KEYS)
    base = doc.get("base")
    if not isinstance(base, str) or not base:
        raise f.fail("base", f"is {_show(base)}", "the params file the points start from")
    base = _resolved_base(path, base)
    if not os.path.isfile(base):
        raise f.fail("base", f"{base} does not exist", "a params file, relative to the spec")
    controllers = doc.get("controllers")
    if controllers is None:
        controllers = [None]
    else:
        controllers = f.items("controllers", controllers)
        if not all(isinstance(c, str) for c in controllers) or len(set(controllers)) != len(controllers):
            raise f.fail("controllers", f"is {controllers!r}", "distinct controller.type names")
    duration = f.number("duration", doc.get("duration"), positive=True)
    metrics = doc.get("metrics")
    if metrics is None:
        metrics = list(METRICS)
    for m in f.items("metrics", metrics):
        if m not in METRICS:
            raise f.fail("metrics", f"{m!r} is not a metric", f"one of {', '.join(METRICS)}")
    axes_raw = doc.get("axes") or []
    if not isinstance(axes_raw, list):
        raise f.fail("axes", f"is {_show(axes_raw)}", "a list of axes")
    axes = tuple(_axis(f, f"axes[{i}]", a, random=False) for i, a in enumerate(axes_raw))
    random = None
    if doc.get("random") is not None:
        r = f.mapping("random", doc["random"], ("draws", "seed", "axes"))
        draws = f.integer("random.draws", r.get("draws"), 1)
        seed = f.integer("random.seed", r.get("seed"), 0)
        raxes = tuple(_axis(f, f"random.axes[{i}]", a, random=True)
                      for i, a in enumerate(f.items("random.axes", r.get("axes"))))
        random = RandomDraws(draws, seed, raxes)
    labels = [a.label for a in axes + (random.axes if random else ())]
    for lab in labels:
        if labels.count(lab) > 1:
            raise f.fail("axes", f"two axes are named {lab!r}", "axis names (name, or the single param) are unique")
    return SweepSpec(path, digest, base, tuple(controllers), duration, tuple(metrics), axes, random)


def write_variant(spec_path: str, folder: str, draws: Optional[int] = None, duration: Optional[float] = None,
                  controllers: Optional[List[str]] = None) -> str:
    """A copy of the spec at ``spec_path`` written into ``folder`` under the same file name, its base made
    absolute and the given fields replaced; returns its path.  ``draws`` keeps the first draws of the spec's
    seed (the sweep draws point by point from one generator), so a smaller study is a prefix of the full one:
    the same points, keys and rows."""
    try:
        doc = read_yaml_file(spec_path)
    except ConfigFileError as exc:
        raise SpecError(str(exc)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("base"), str):
        raise SpecError(f"{spec_path}: base: missing, rule: the params file the points start from")
    doc["base"] = _resolved_base(spec_path, doc["base"])
    if draws is not None:
        if not isinstance(doc.get("random"), dict):
            raise SpecError(f"{spec_path}: random: missing, rule: a spec with random draws to take the first of")
        doc["random"]["draws"] = int(draws)
    if duration is not None:
        doc["duration"] = float(duration)
    if controllers is not None:
        doc["controllers"] = list(controllers)
    path = os.path.join(folder, os.path.basename(spec_path))
    with open(path, "w", encoding="utf-8") as stream:
        yaml.safe_dump(doc, stream, sort_keys=False)
    return path
