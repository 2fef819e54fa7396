"""ROS parameters for the two nodes, declared from the one schema.

:func:`declare_schema_parameters` declares every parameter of
``schema.params_for(node)`` plus the node's own node-only parameters
(:class:`NodeParam`, timing and output options that no params file block of the
offline tools carries) with a ``ParameterDescriptor`` each: description and SI
unit, read-only flag, the schema's rules as ``additional_constraints`` and a
``FloatingPointRange`` / ``IntegerRange`` where a rule is a simple scalar range.

Values are validated before anything is declared, by the same
:func:`schema.validate_params` the offline CLI uses, so a bad params file ends
the node with the same one-line message ``blfanbg simulate`` prints.  At run
time :class:`ParameterGuard` validates a ``set_parameters`` request (type,
rules, cross-field rules on the merged set) in the on-set callback; the node
applies accepted values in its post-set callback.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Sequence, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)

from . import schema
from .schema import ParameterError

_ROS_TYPES = {
    "double": ParameterType.PARAMETER_DOUBLE,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "string": ParameterType.PARAMETER_STRING,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
    "integer": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
}

# Parameters rclpy itself declares or interprets; a params file may set them.
_ROS_BUILTIN = ("use_sim_time", "start_type_description_service")
_ROS_BUILTIN_PREFIXES = ("qos_overrides.",)

_RULE_TEXT = {
    "gt<>": "> {0}",
    "gt_eq<>": ">= {0}",
    "lt<>": "< {0}",
    "lt_eq<>": "<= {0}",
    "bounds<>": "in [{0}, {1}]",
    "one_of<>": "one of {0}",
    "not_empty<>": "not empty",
    "unique<>": "entries unique",
    "size_of_joints<>": "one element per joint",
    "size_of_twice_joints<>": "two elements per joint",
    "size_multiple_of_joints<>": "a non-zero multiple of the joint count",
    "element_gt<>": "each element > {0}",
    "element_gt_eq<>": "each element >= {0}",
    "element_open_bounds<>": "each element in ({0}, {1})",
    "element_bounds<>": "each element in [{0}, {1}]",
}


class NodeParameterError(ParameterError):
    """A node-only parameter (not in the schema) broke its rule."""


@dataclass(frozen=True)
class NodeParam:
    """A parameter only one ROS node has (timing, outputs); not part of a scenario.

    ``rules`` use the schema's rule names (``gt<>``, ``gt_eq<>``, ``one_of<>``)
    so the descriptor, the check and the docs read the same way.
    """
    name: str
    type: str
    default: Any
    description: str
    unit: str = ""
    read_only: bool = True
    rules: Tuple[Tuple[str, Tuple[Any, ...]], ...] = field(default_factory=tuple)


def to_python(value: Any) -> Any:
    """rclpy hands arrays over as ``array.array`` or tuples; the schema wants lists."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


# --------------------------------------------------------------------------- descriptors

def _constraints_text(rules: Sequence[Tuple[str, Tuple[Any, ...]]], unit: str) -> str:
    parts = []
    for rule, args in rules:
        template = _RULE_TEXT.get(rule, rule)
        shown = [", ".join(a) if isinstance(a, list) else a for a in args]
        parts.append(template.format(*shown))
    return "; ".join(parts)


def _scalar_range(kind: str, rules: Sequence[Tuple[str, Tuple[Any, ...]]]):
    """The closed interval the scalar rules allow, or None; strict bounds stay in the text."""
    low, high = -math.inf, math.inf
    found = False
    for rule, args in rules:
        if rule in ("gt<>", "gt_eq<>"):
            low, found = max(low, args[0]), True
        elif rule in ("lt<>", "lt_eq<>"):
            high, found = min(high, args[0]), True
        elif rule == "bounds<>":
            low, high, found = max(low, args[0]), min(high, args[1]), True
    if not found:
        return None
    if kind == "double":
        return FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
    if kind == "integer":
        lo = int(low) if math.isfinite(low) else -(2 ** 63)
        hi = int(high) if math.isfinite(high) else 2 ** 63 - 1
        return IntegerRange(from_value=lo, to_value=hi, step=0)
    return None


def make_descriptor(name: str, kind: str, description: str, unit: str, read_only: bool,
                    rules: Sequence[Tuple[str, Tuple[Any, ...]]], cross_rules: Sequence[str] = ()) -> ParameterDescriptor:
    """A static-typed descriptor for one parameter."""
    text = description + (f" [{unit}]" if unit else "")
    constraints = _constraints_text(rules, unit)
    if cross_rules:
        constraints = "; ".join(filter(None, [constraints, "cross-field: " + ", ".join(cross_rules)]))
    d = ParameterDescriptor(name=name, type=_ROS_TYPES[kind], description=text,
                            additional_constraints=constraints, read_only=read_only)
    rng = _scalar_range(kind, rules)
    if isinstance(rng, FloatingPointRange):
        d.floating_point_range = [rng]
    elif isinstance(rng, IntegerRange):
        d.integer_range = [rng]
    return d


def _cross_rules_for(name: str) -> List[str]:
    """Titles of the cross-field rules that mention ``name`` (for the descriptor text)."""
    words = {
        "delta > xi (eq. 19)": ("gains.surface1.delta", "gains.surface1.xi", "gains.surface2.delta",
                                "gains.surface2.xi"),
        "torque.min < torque.max (eq. 9)": ("torque.min", "torque.max"),
        "y_min(t) < y_max(t) for all t": ("bounds.lower.offset", "bounds.lower.amplitude", "bounds.upper.offset",
                                          "bounds.upper.amplitude"),
        "reference arrays share one layout": ("reference.amplitude", "reference.frequency", "reference.phase"),
        "one width per neuron": ("network.centers", "network.widths"),
        "two_link has 2 joints": ("arm.model", "joints"),
    }
    return [title for title, _ in schema.CROSS_RULES if name in words.get(title, ())]


def schema_descriptor(p: schema.ParamDef) -> ParameterDescriptor:
    return make_descriptor(p.name, p.type, p.description, p.unit, p.read_only, p.validation,
                           _cross_rules_for(p.name))


def node_descriptor(p: NodeParam) -> ParameterDescriptor:
    return make_descriptor(p.name, p.type, p.description, p.unit, p.read_only, p.rules)


# --------------------------------------------------------------------------- node-only values

def _python_type_ok(kind: str, value: Any) -> bool:
    if kind == "double":
        return isinstance(value, float)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "string":
        return isinstance(value, str)
    return isinstance(value, list)


def validate_node_value(p: NodeParam, value: Any) -> Any:
    """Check a node-only parameter; raise :class:`NodeParameterError` naming it and the rule."""
    value = to_python(value)
    if not _python_type_ok(p.type, value):
        hint = f" (write {value}.0 for a double)" if p.type == "double" and isinstance(value, int) else ""
        raise NodeParameterError(f"{p.name}: expected {p.type}, got {type(value).__name__} {value!r}{hint}")
    for rule, args in p.rules:
        ok = {
            "gt<>": lambda: value > args[0],
            "gt_eq<>": lambda: value >= args[0],
            "lt<>": lambda: value < args[0],
            "lt_eq<>": lambda: value <= args[0],
            "bounds<>": lambda: args[0] <= value <= args[1],
            "one_of<>": lambda: value in args[0],
        }[rule]()
        if p.type == "double" and not math.isfinite(value):
            ok = False
        if not ok:
            raise NodeParameterError(f"{p.name}: value is {value!r}, rule {rule}: must be "
                                     + _constraints_text([(rule, args)], p.unit))
    return value


# --------------------------------------------------------------------------- declaration

def parameter_overrides(node) -> Dict[str, Any]:
    """The values rcl parsed from ``--params-file`` / ``-p`` for this node, as Python values.

    rclpy keeps them in ``Node._parameter_overrides`` (no public accessor exists in
    Jazzy); they are needed to report unknown names and to validate before declaring.
    """
    raw = getattr(node, "_parameter_overrides", {}) or {}
    return {name: to_python(param.value) for name, param in raw.items()}


def _is_builtin(name: str) -> bool:
    return name in _ROS_BUILTIN or name.startswith(_ROS_BUILTIN_PREFIXES)


def declare_schema_parameters(node, block: str, node_params: Sequence[NodeParam]) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Validate the overrides, then declare every parameter; return (schema values, node-only values).

    Raises :class:`ParameterError` with the schema's one-line message for any
    unknown name, wrong type or broken rule (nothing is declared then).  A
    node-only parameter that the schema defines as well is declared from the
    schema (so moving one into params_schema.yaml needs no change here), and its
    value is in both returned dicts.
    """
    overrides = parameter_overrides(node)
    known = schema.params_for(block)
    own = {p.name: p for p in node_params if p.name not in known}
    full_name = schema.NODE_NAMES[block]
    scenario_values: Dict[str, Any] = {}
    for name, value in overrides.items():
        if name in known:
            scenario_values[name] = value
        elif name not in own and not _is_builtin(name):
            where = ""
            if name in schema.load_schema():
                nodes = schema.load_schema()[name].nodes
                where = f" (it belongs to the {'/'.join(schema.NODE_NAMES[n] for n in nodes)} block)"
            raise ParameterError(f"{name}: unknown parameter for {full_name}{where}")
    values = schema.validate_params(block, scenario_values)
    extras = {p.name: validate_node_value(p, overrides.get(p.name, p.default)) for p in own.values()}
    for name, p in known.items():
        node.declare_parameter(name, values[name], schema_descriptor(p), ignore_override=True)
    for p in own.values():
        node.declare_parameter(p.name, extras[p.name], node_descriptor(p), ignore_override=True)
    extras.update({p.name: values[p.name] for p in node_params if p.name in known})
    return values, extras


# --------------------------------------------------------------------------- runtime changes

class ParameterGuard:
    """Validates a ``set_parameters`` request against the schema and the node-only rules.

    ``values`` is the node's current canonical schema set; :meth:`check` is the
    body of the on-set callback and :meth:`accepted` turns the (already
    accepted) list into canonical values for the post-set callback, split into
    scenario changes and node-only (how the node runs) changes.
    """

    def __init__(self, block: str, values: Dict[str, Any], node_params: Sequence[NodeParam]) -> None:
        self.block = block
        self.values = dict(values)
        self.known = schema.params_for(block)
        self.node_param_names = {p.name for p in node_params}
        self.node_params = {p.name: p for p in node_params if p.name not in self.known}

    def _canonical(self, changes: Mapping[str, Any]) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        n_joints = len(self.values["joints"])
        validated = {}
        for name, value in changes.items():
            if name in self.known:
                validated[name] = schema.validate_value(name, to_python(value), n_joints)
            elif name in self.node_params:
                validated[name] = validate_node_value(self.node_params[name], value)
        merged = dict(self.values)
        merged.update({k: v for k, v in validated.items() if k in self.known})
        schema.check_cross_rules(merged)
        scenario = {k: v for k, v in validated.items() if k not in self.node_param_names}
        extras = {k: v for k, v in validated.items() if k in self.node_param_names}
        return scenario, extras

    def check(self, parameters) -> SetParametersResult:
        """On-set callback: accept or reject the whole list with the rule that failed."""
        try:
            self._canonical({p.name: p.value for p in parameters})
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def accepted(self, parameters) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        """Post-set: commit the accepted values; return (scenario changes, node-only changes)."""
        scenario, extras = self._canonical({p.name: p.value for p in parameters})
        self.values.update({k: v for k, v in {**scenario, **extras}.items() if k in self.known})
        return scenario, extras
