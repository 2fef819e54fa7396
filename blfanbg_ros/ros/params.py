"""ROS parameters for the two nodes, declared from the one schema.

:func:`declare_schema_parameters` declares every parameter of
``schema.params_for(node)``, both scopes (the scenario, and the node options:
timing, outputs, watchdogs), with a ``ParameterDescriptor`` each: description
and SI unit, read-only flag, the schema's rules as ``additional_constraints``
and a ``FloatingPointRange`` / ``IntegerRange`` where a rule is a simple scalar
range.

Values are validated before anything is declared, by the same
:func:`schema.validate_block` the offline CLI uses, so a bad params file ends
the node with the same one-line message ``blfanbg simulate`` prints.  At run
time :class:`ParameterGuard` validates a ``set_parameters`` request (type,
rules, cross-field rules on the merged set) in the on-set callback; the node
applies accepted values in its post-set callback.
"""

from __future__ import annotations

import array
import math
import sys
from typing import Any, Dict, List, Mapping, Sequence, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)

from blfanbg_ros.core.command_gate import SESSION_PARAMETER
from blfanbg_ros.core import schema
from blfanbg_ros.core.schema import ParameterError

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
# parameters a node declares itself, read-only and drawn at start (not settings, so not in the schema): a params
# file may carry one (a `ros2 param dump` of a running node) and it is ignored
RUNTIME_PARAMETERS = {"controller": (SESSION_PARAMETER,)}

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
    "size_of_joints_or_one<>": "one element per joint, or one for every joint",
    "size_of_twice_joints<>": "two elements per joint",
    "size_multiple_of_joints<>": "a non-zero multiple of the joint count",
    "element_gt<>": "each element > {0}",
    "element_gt_eq<>": "each element >= {0}",
    "element_open_bounds<>": "each element in ({0}, {1})",
    "element_bounds<>": "each element in [{0}, {1}]",
}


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


def params_files(argv: Sequence[str]) -> List[str]:
    """The PATH of every ``--params-file PATH`` inside a ``--ros-args`` section of ``argv``."""
    argv = list(argv)
    files, in_ros_args = [], False
    for i, arg in enumerate(argv[:-1]):
        if arg in ("--ros-args", "--"):
            in_ros_args = arg == "--ros-args"
        elif in_ros_args and arg == "--params-file":
            files.append(argv[i + 1])
    return files


def check_own_block(fqn: str, argv: Sequence[str] = None) -> None:
    """A node given params files must find a block of its own in one (``blfanbg_sim:``, ``/**/blfanbg_sim:``);
    rclpy would otherwise start it silently on the defaults.  Without a params file, defaults are what was asked."""
    files = params_files(sys.argv if argv is None else argv)
    try:
        missing = schema.missing_node_block(files, fqn) if files else None
    except schema.ConfigFileError as exc:  # the nodes end on a ParameterError with its one line
        raise ParameterError(str(exc)) from None
    if missing:
        raise ParameterError(str(missing))


def declare_schema_parameters(node, block: str, argv: Sequence[str] = None) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Validate the overrides, then declare every parameter of ``block``; return (scenario values,
    node options), split by the schema's ``scope``.

    Raises :class:`ParameterError` with the schema's one-line message for any
    unknown name, wrong type or broken rule, or when the params files (of ``argv``,
    default ``sys.argv``) have no block of this node's own (nothing is declared then).
    """
    check_own_block(node.get_fully_qualified_name(), argv)
    overrides = parameter_overrides(node)
    known = schema.params_for(block)
    given: Dict[str, Any] = {}
    for name, value in overrides.items():
        if name in known:
            given[name] = value
        elif not _is_builtin(name) and name not in RUNTIME_PARAMETERS.get(block, ()):
            raise schema.unknown_parameter(name, block)
    values, options = schema.validate_block(block, given)
    for name, p in known.items():
        node.declare_parameter(name, {**values, **options}[name], schema_descriptor(p), ignore_override=True)
    return values, options


# --------------------------------------------------------------------------- runtime changes

class ParameterGuard:
    """Validates a ``set_parameters`` request against the schema (both scopes).

    ``values`` is the node's current canonical scenario set; :meth:`check` is the
    body of the on-set callback and :meth:`accepted` turns the (already
    accepted) list into canonical values for the post-set callback, split into
    scenario changes and node-option (how the node runs) changes.
    """

    def __init__(self, block: str, values: Dict[str, Any]) -> None:
        self.block = block
        self.values = dict(values)
        self.known = schema.params_for(block)

    def _canonical(self, changes: Mapping[str, Any]) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        n_joints = len(self.values["joints"])
        validated = {name: schema.validate_value(name, to_python(value), n_joints)
                     for name, value in changes.items() if name in self.known}
        scenario = {k: v for k, v in validated.items() if self.known[k].scope == "scenario"}
        options = {k: v for k, v in validated.items() if self.known[k].scope == "node"}
        merged = dict(self.values)
        merged.update(scenario)
        schema.check_cross_rules(merged)
        return scenario, options

    def check(self, parameters) -> SetParametersResult:
        """On-set callback: accept or reject the whole list with the rule that failed."""
        try:
            self._canonical({p.name: p.value for p in parameters})
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def accepted(self, parameters) -> Tuple[Dict[str, Any], Dict[str, Any]]:
        """Post-set: commit the accepted values; return (scenario changes, node-option changes)."""
        scenario, options = self._canonical({p.name: p.value for p in parameters})
        self.values.update(scenario)
        return scenario, options
