"""A spec's points: every combination of its axes, each validated by the schema before anything runs."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any, Dict, List, Tuple

import numpy as np

from blfanbg_ros.bag.manifest import canonical_json
from blfanbg_ros.core.schema import (NODE_NAMES, ParameterError, load_params_file, load_schema, read_params_file,
                                     validate_params)
from blfanbg_ros.core.simulation import run_steps, scenario_from_params
from blfanbg_ros.study.errors import SpecError
from blfanbg_ros.study.spec import Axis, SweepSpec


@dataclass(frozen=True)
class Point:
    """One run of a sweep: both node blocks in full (validated), the duration and what the axes set."""
    index: int
    key: str                    # sha256 of the validated blocks and the duration
    controller: str             # controller.type
    duration: float             # s
    sim: Dict[str, Any]         # validated blfanbg_sim scenario parameters
    ctl: Dict[str, Any]         # validated blfanbg_controller scenario parameters
    axes: Dict[str, Any]        # axis label -> the value it swept


def point_key(sim: Dict[str, Any], ctl: Dict[str, Any], duration: float) -> str:
    """What identifies a run: both validated blocks (controller.type among them) and the duration."""
    doc = {"blfanbg_sim": sim, "blfanbg_controller": ctl, "duration_s": duration}
    return hashlib.sha256(canonical_json(doc).encode("utf-8")).hexdigest()


def axis_column_value(value: Any) -> Any:
    """An axis value as stored in its results column: a number as float, anything else as JSON text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return json.dumps(value)


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_param(axis: Axis, name: str, value: Any, n: int, base: Any) -> Any:
    """The parameter value an axis value gives ``name`` (broadcast, scaled, ints made doubles)."""
    kind = load_schema()[name].type
    if axis.mode == "scale":
        if not _numeric(value):
            return value  # the schema names it (a scale factor that is not a number)
        return [float(value) * b for b in base] if kind == "double_array" else float(value) * base
    if kind == "double_array" and _numeric(value):
        return [float(value)] * n
    if kind == "double_array" and isinstance(value, list):
        return [float(v) if _numeric(v) else v for v in value]
    if kind == "double" and _numeric(value):
        return float(value)
    return value


def _draws(spec: SweepSpec, n: int) -> List[Dict[str, Any]]:
    """The random axes' values, draw by draw (one generator, seeded, axes drawn in spec order)."""
    if spec.random is None:
        return [{}]
    rng = np.random.default_rng(spec.random.seed)
    out = []
    for _ in range(spec.random.draws):
        d = {}
        for a in spec.random.axes:
            kind, args = a.distribution
            size = n if a.per_joint else None
            if kind == "choice":
                v = args[int(rng.integers(len(args)))] if size is None else [args[int(i)] for i in
                                                                               rng.integers(len(args), size=n)]
            elif kind == "uniform":
                v = rng.uniform(args[0], args[1], size)
            elif kind == "loguniform":
                v = np.exp(rng.uniform(np.log(args[0]), np.log(args[1]), size))
            else:
                v = rng.normal(args[0], args[1], size)
            d[a.label] = v.tolist() if isinstance(v, np.ndarray) else (float(v) if isinstance(v, np.floating) else v)
        out.append(d)
    return out


def _targets(axis: Axis, name: str) -> Tuple[str, ...]:
    nodes = load_schema()[name].nodes
    return tuple(nodes) if axis.node == "both" else (axis.node,)


def expand(spec: SweepSpec) -> List[Point]:
    """Every point of the spec, in order (controllers outermost, then the axes, then the draws), each
    validated by the schema; the first that breaks a rule is a one-line SpecError naming it."""
    try:
        base = load_params_file(spec.base)
    except ParameterError as exc:
        raise SpecError(f"{spec.path}: base: {exc}") from None
    raw_base = read_params_file(spec.base)
    n = len(base["sim"]["joints"])
    all_axes = spec.axes + (spec.random.axes if spec.random else ())
    draws = _draws(spec, n)
    points: List[Point] = []
    seen: Dict[str, int] = {}
    combos = itertools.product(spec.controllers, itertools.product(*(a.values for a in spec.axes)), draws)
    for index, (controller, grid_values, draw) in enumerate(combos):
        swept = {a.label: v for a, v in zip(spec.axes, grid_values)}
        swept.update(draw)
        raw = {node: dict(raw_base[node]) for node in NODE_NAMES}
        for a in all_axes:
            for name in a.params:
                for node in _targets(a, name):
                    raw[node][name] = _as_param(a, name, swept[a.label], n, base[node][name])
        if controller is not None:
            raw["controller"]["controller.type"] = controller
        where = ", ".join([f"controller={controller}"] * (controller is not None)
                          + [f"{k}={v}" for k, v in swept.items()])
        where = f" ({where})" if where else ""  # a spec without axes is one point: the base file
        point = _validated(spec, index, where, raw, swept)
        if point.key in seen:
            raise SpecError(f"{spec.path}: point {index}{where}: is the same run as point {seen[point.key]}, "
                            "rule: every point of a sweep is a different run")
        seen[point.key] = index
        points.append(point)
    return points


def _validated(spec: SweepSpec, index: int, where: str, raw: Dict[str, Dict], swept: Dict[str, Any]) -> Point:
    def fail(text: str) -> SpecError:
        return SpecError(f"{spec.path}: point {index}{where}: {text}")
    blocks = {}
    for node in NODE_NAMES:
        try:
            blocks[node] = validate_params(node, raw[node])
        except ParameterError as exc:
            raise fail(f"{NODE_NAMES[node]}: {exc}") from None
    sim, ctl = blocks["sim"], blocks["controller"]
    for name in ("joints", "dt"):
        if sim[name] != ctl[name]:
            raise fail(f"{name}: blfanbg_sim has {sim[name]!r} but blfanbg_controller has {ctl[name]!r}, "
                       "rule: both nodes must agree (sweep it with node: both)")
    try:
        scenario = scenario_from_params("sweep", sim, ctl)  # the start inside the constraints, the arm loads
        run_steps(scenario, spec.duration)  # simulate's own rule: at least one period, series that fit in memory
    except ParameterError as exc:
        raise fail(str(exc)) from None
    return Point(index, point_key(sim, ctl, spec.duration), ctl["controller.type"], spec.duration, sim, ctl, swept)
