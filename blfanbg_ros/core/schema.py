"""The one parameter schema: definitions, validation and params-file loading.

``params_schema.yaml`` beside this module is the single source.  The ROS nodes
declare their parameters from it, the offline CLI validates config files with
it, and ``docs/parameters.md`` is generated from it.  Imports no ROS.

Every rule failure raises :class:`ParameterError` (a ``ValueError``) whose
message names the parameter and the rule, e.g.::

    gains.surface1.beta: element 0 is 1.5, rule element_open_bounds<>: must be in (0, 1)
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from functools import lru_cache
from types import MappingProxyType
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import yaml

SCHEMA_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "params_schema.yaml")
NODE_NAMES = {"sim": "blfanbg_sim", "controller": "blfanbg_controller"}


def shipped_config_dir(package_dir: Optional[str] = None) -> str:
    """The package's shipped ``config/`` folder: the checkout's, beside the package folder, else an install's
    ``<prefix>/share/blfanbg_ros/config`` (setup.py's data_files) for each prefix of AMENT_PREFIX_PATH, then
    sys.prefix.  The checkout's path when none exists (a caller's error then names it)."""
    import sys
    package_dir = package_dir or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    checkout = os.path.join(os.path.dirname(package_dir), "config")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for candidate in [checkout] + [os.path.join(p, "share", "blfanbg_ros", "config") for p in prefixes]:
        if os.path.isfile(os.path.join(candidate, "step.yaml")):
            return candidate
    return checkout


class ParameterError(ValueError):
    """A parameter value broke a schema rule; the message names both."""


class ConfigFileError(ValueError):
    """A params file is missing, unreadable or not a ROS 2 params file."""


@dataclass(frozen=True)
class ParamDef:
    name: str
    type: str  # double, double_array, string, string_array, integer, bool
    default: Any
    description: str
    nodes: Tuple[str, ...]
    unit: str = ""
    read_only: bool = False
    validation: Tuple[Tuple[str, Tuple[Any, ...]], ...] = field(default_factory=tuple)
    # scenario: what is simulated or controlled (the offline tools use it, the params hash covers it);
    # node: how a ROS node runs (timing, outputs, watchdogs); the offline tools validate it and ignore it
    scope: str = "scenario"


# libyaml's parser where PyYAML was built with it (the wheels are): the same documents as the pure-Python
# SafeLoader (test_schema checks every shipped file), some 10x faster; the pure-Python parse of the schema and a
# config was ~0.8 s of every process that loads parameters (cProfile of ``blfanbg paper``)
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


_TYPES = ("double", "double_array", "string", "string_array", "integer", "bool")
SCOPES = ("scenario", "node")


@lru_cache(maxsize=1)
def load_schema() -> Dict[str, ParamDef]:
    """Return ``{name: ParamDef}`` in file order."""
    with open(SCHEMA_PATH, "r", encoding="utf-8") as stream:
        raw = yaml.load(stream, Loader=SAFE_LOADER)  # noqa: S506 - a safe loader
    schema: Dict[str, ParamDef] = {}
    for name, entry in raw.items():
        if entry["type"] not in _TYPES:
            raise AssertionError(f"schema: {name} has unknown type {entry['type']}")
        scope = entry.get("scope", "scenario")
        if scope not in SCOPES:
            raise AssertionError(f"schema: {name} has unknown scope {scope}")
        rules = tuple((rule, tuple(args or ())) for rule, args in (entry.get("validation") or {}).items())
        schema[name] = ParamDef(
            name=name,
            type=entry["type"],
            default=entry["default_value"],
            description=entry["description"],
            nodes=tuple(entry["nodes"]),
            unit=str(entry.get("unit", "")),
            read_only=bool(entry.get("read_only", False)),
            validation=rules,
            scope=scope,
        )
    return schema


@lru_cache(maxsize=None)
def params_for(node: str, scope: Optional[str] = None) -> Mapping[str, ParamDef]:
    """The parameters one node block carries (``node`` is ``sim`` or ``controller``), of one
    ``scope`` (``scenario`` or ``node``) or of both (None); read-only, made once (a sweep validates thousands of
    blocks)."""
    return MappingProxyType({name: p for name, p in load_schema().items()
                             if node in p.nodes and (scope is None or p.scope == scope)})


def defaults(node: str, scope: Optional[str] = "scenario") -> Dict[str, Any]:
    return {name: _copy(p.default) for name, p in params_for(node, scope).items()}


def _copy(value: Any) -> Any:
    return list(value) if isinstance(value, list) else value


# --------------------------------------------------------------------------- types

def check_type(p: ParamDef, value: Any) -> Any:
    """Return ``value`` in canonical Python form, or raise naming the expected type.

    As strict as rclpy: an integer is not a double (write ``1.0``), so a file
    that passes here also loads with ``--params-file`` on a real Jazzy install.
    """
    def fail(got: str) -> ParameterError:
        return ParameterError(f"{p.name}: expected {p.type}, got {got}")

    kind = p.type
    if kind == "double":
        if isinstance(value, float):
            return value
        raise fail(_describe(value))
    if kind == "integer":
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise fail(_describe(value))
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise fail(_describe(value))
    if kind == "string":
        if isinstance(value, str):
            return value
        raise fail(_describe(value))
    if not isinstance(value, (list, tuple)):
        raise fail(_describe(value))
    values = list(value)
    if kind == "double_array":
        for i, v in enumerate(values):
            if not isinstance(v, float):
                raise ParameterError(
                    f"{p.name}: expected double_array, element {i} is {_describe(v)}"
                    + (" (write it with a decimal point)" if isinstance(v, int) and not isinstance(v, bool) else ""))
        return values
    if kind == "string_array":
        for i, v in enumerate(values):
            if not isinstance(v, str):
                raise ParameterError(f"{p.name}: expected string_array, element {i} is {_describe(v)}")
        return values
    raise AssertionError(kind)


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"bool {value}"
    if isinstance(value, int):
        return f"integer {value} (write {value}.0 for a double)"
    if isinstance(value, float):
        return f"double {value}"
    if isinstance(value, str):
        return f"string {value!r}"
    if value is None:
        return "nothing (null)"
    if isinstance(value, (list, tuple)):
        return f"array {list(value)!r}"
    return type(value).__name__


# --------------------------------------------------------------------------- rules

def _elements(value: Any) -> List[Any]:
    return list(value) if isinstance(value, list) else [value]


def _check_rule(p: ParamDef, rule: str, args: Tuple[Any, ...], value: Any, n_joints: Optional[int]) -> None:
    def fail(detail: str, explanation: str) -> None:
        raise ParameterError(f"{p.name}: {detail}, rule {rule}: {explanation}")

    if rule in ("gt<>", "gt_eq<>", "lt<>", "lt_eq<>", "bounds<>"):
        if not math.isfinite(value):
            fail(f"value is {value}", "must be finite")
        if rule == "gt<>" and not value > args[0]:
            fail(f"value is {value}", f"must be > {args[0]}")
        if rule == "gt_eq<>" and not value >= args[0]:
            fail(f"value is {value}", f"must be >= {args[0]}")
        if rule == "lt<>" and not value < args[0]:
            fail(f"value is {value}", f"must be < {args[0]}")
        if rule == "lt_eq<>" and not value <= args[0]:
            fail(f"value is {value}", f"must be <= {args[0]}")
        if rule == "bounds<>" and not args[0] <= value <= args[1]:
            fail(f"value is {value}", f"must be in [{args[0]}, {args[1]}]")
    elif rule == "one_of<>":
        if value not in args[0]:
            fail(f"value is {value!r}", f"must be one of {', '.join(args[0])}")
    elif rule == "not_empty<>":
        if len(value) == 0:
            fail("it is empty", "must not be empty")
    elif rule == "unique<>":
        seen = set()
        for v in value:
            if v in seen:
                fail(f"{v!r} appears twice", "entries must be unique")
            seen.add(v)
    elif rule in ("size_of_joints<>", "size_of_twice_joints<>", "size_multiple_of_joints<>",
                  "size_of_joints_or_one<>"):
        if n_joints is None:
            return
        size = len(value)
        if rule == "size_of_joints<>" and size != n_joints:
            fail(f"has {size} elements", f"must have one per joint ({n_joints})")
        if rule == "size_of_joints_or_one<>" and size not in (1, n_joints):
            fail(f"has {size} elements", f"must have one per joint ({n_joints}) or one for every joint")
        if rule == "size_of_twice_joints<>" and size != 2 * n_joints:
            fail(f"has {size} elements", f"must have two per joint ({2 * n_joints})")
        if rule == "size_multiple_of_joints<>" and (size == 0 or size % n_joints):
            fail(f"has {size} elements", f"must be a non-zero multiple of the joint count ({n_joints})")
    elif rule.startswith("element_"):
        checks = {
            "element_gt<>": (lambda v: v > args[0], lambda: f"must be > {args[0]}"),
            "element_gt_eq<>": (lambda v: v >= args[0], lambda: f"must be >= {args[0]}"),
            "element_open_bounds<>": (lambda v: args[0] < v < args[1], lambda: f"must be in ({args[0]:g}, {args[1]:g})"),
            "element_bounds<>": (lambda v: args[0] <= v <= args[1], lambda: f"must be in [{args[0]:g}, {args[1]:g}]"),
        }
        ok, text = checks[rule]
        for i, v in enumerate(_elements(value)):
            if not math.isfinite(v):
                fail(f"element {i} is {v}", "elements must be finite")
            if not ok(v):
                fail(f"element {i} is {v}", text())
    else:
        raise AssertionError(f"schema: unknown rule {rule} on {p.name}")


def _finite_check(p: ParamDef, value: Any) -> None:
    if p.type in ("double", "double_array"):
        for i, v in enumerate(_elements(value)):
            if not math.isfinite(v):
                where = f"element {i} is" if p.type == "double_array" else "value is"
                raise ParameterError(f"{p.name}: {where} {v}, rule finite: must be a finite number")


# (name, joint count, repr of the value) -> its canonical form, for values that passed.  A sweep's points share
# all but their swept values, so each of those is checked once, not once a point; repr tells 1 from 1.0 and
# True, and -0.0 from 0.0, which == and hash do not.
_PASSED: Dict[Tuple[str, Optional[int], str], Any] = {}
_PASSED_MAX = 200_000


def validate_value(name: str, value: Any, n_joints: Optional[int]) -> Any:
    """Type-check and rule-check one value; return it in canonical form."""
    key = (name, n_joints, repr(value))
    if key in _PASSED:
        return _copy(_PASSED[key])
    canonical = _validate_value(name, value, n_joints)
    if len(_PASSED) >= _PASSED_MAX:
        _PASSED.clear()
    _PASSED[key] = _copy(canonical)
    return canonical


def _validate_value(name: str, value: Any, n_joints: Optional[int]) -> Any:
    schema = load_schema()
    if name not in schema:
        raise ParameterError(f"{name}: unknown parameter")
    p = schema[name]
    value = check_type(p, value)
    _finite_check(p, value)
    for rule, args in p.validation:
        _check_rule(p, rule, args, value, n_joints)
    return value


# --------------------------------------------------------------------------- cross-field rules

def _per_joint_pairs(values: Mapping[str, Any], a: str, b: str):
    if a in values and b in values:
        for i, (x, y) in enumerate(zip(values[a], values[b])):
            yield i, x, y


def _rule_delta_gt_xi(values):
    for s in ("1", "2"):
        for i, d, x in _per_joint_pairs(values, f"gains.surface{s}.delta", f"gains.surface{s}.xi"):
            if not d > x:
                return (f"gains.surface{s}.delta", f"element {i} is {d} and gains.surface{s}.xi is {x}",
                        "delta > xi, so the rate gain of eq. 19 stays positive")
    return None


def _rule_torque_order(values):
    for i, lo, hi in _per_joint_pairs(values, "torque.min", "torque.max"):
        if not lo < hi:
            return ("torque.min", f"element {i} is {lo} and torque.max is {hi}", "torque.min < torque.max (eq. 9)")
    return None


def _rule_bounds_order(values):
    keys = ["bounds.lower.offset", "bounds.lower.amplitude", "bounds.upper.offset", "bounds.upper.amplitude"]
    if not all(k in values for k in keys):
        return None
    for i, (lo, la, hi, ha) in enumerate(zip(*(values[k] for k in keys))):
        if not hi - lo > abs(la) + abs(ha):
            return ("bounds.upper.offset",
                    f"element {i}: upper.offset - lower.offset = {hi - lo:g} but |lower.amplitude| + |upper.amplitude| = {abs(la) + abs(ha):g}",
                    "y_min(t) < y_max(t) for all t needs upper.offset - lower.offset > |lower.amplitude| + |upper.amplitude|")
    return None


def _rule_reference_layout(values):
    keys = ["reference.amplitude", "reference.frequency", "reference.phase"]
    if all(k in values for k in keys):
        sizes = [len(values[k]) for k in keys]
        if len(set(sizes)) != 1:
            return ("reference.frequency", f"sizes are amplitude {sizes[0]}, frequency {sizes[1]}, phase {sizes[2]}",
                    "reference.amplitude, reference.frequency and reference.phase must have the same size")
    return None


def _rule_network_layout(values):
    if "network.centers" in values and "network.widths" in values:
        if len(values["network.centers"]) != len(values["network.widths"]):
            return ("network.widths", f"has {len(values['network.widths'])} elements, network.centers has {len(values['network.centers'])}",
                    "one width per neuron")
    return None


def _rule_arm_layout(values):
    model = values.get("arm.model")
    n = len(values.get("joints", ()))
    if model == "urdf":
        if not values.get("arm.urdf"):
            return "arm.urdf", "is empty", "arm.model urdf needs a URDF path, package:// URI or robot name"
        return None
    for name in ("arm.link_masses", "arm.link_lengths"):
        if name in values and len(values[name]) != n:
            return name, f"has {len(values[name])} elements", f"{model} needs one per joint ({n})"
    return None


def _rule_two_link(values):
    if values.get("arm.model") == "two_link" and "joints" in values and len(values["joints"]) != 2:
        return ("arm.model", f"is two_link with {len(values['joints'])} joints", "two_link (eq. 51) has exactly 2 joints; use planar_chain")
    return None


def _rule_state_age_source(values):
    age, source = values.get("timing.max_state_age", 0.0), values.get("timing.time_source", "steps")
    if age > 0.0 and source != "stamps":
        return ("timing.max_state_age", f"is {age:g} s with timing.time_source {source}",
                "a state's age needs timing.time_source stamps (steps stamps are sim time; clock does not read "
                "stamps); set it to 0 or use stamps")
    return None


CROSS_RULES: Tuple[Tuple[str, Callable[[Mapping[str, Any]], Optional[Tuple[str, str, str]]]], ...] = (
    ("delta > xi (eq. 19)", _rule_delta_gt_xi),
    ("torque.min < torque.max (eq. 9)", _rule_torque_order),
    ("y_min(t) < y_max(t) for all t", _rule_bounds_order),
    ("reference arrays share one layout", _rule_reference_layout),
    ("one width per neuron", _rule_network_layout),
    ("two_link has 2 joints", _rule_two_link),
    ("link masses and lengths: one per joint (two_link, planar_chain); arm.urdf set (urdf)", _rule_arm_layout),
    ("timing.max_state_age only with timing.time_source stamps", _rule_state_age_source),
)


def check_cross_rules(values: Mapping[str, Any]) -> None:
    for _, rule in CROSS_RULES:
        broken = rule(values)
        if broken:
            name, detail, explanation = broken
            raise ParameterError(f"{name}: {detail}, rule: {explanation}")


def unknown_parameter(name: str, node: str) -> ParameterError:
    """The error for a name that ``node``'s block does not carry (says which block does)."""
    hint = ""
    if name in load_schema():
        hint = f" (it belongs to the {'/'.join(NODE_NAMES[n] for n in load_schema()[name].nodes)} block)"
    return ParameterError(f"{name}: unknown parameter for {NODE_NAMES[node]}{hint}")


def validate_block(node: str, values: Mapping[str, Any]) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Validate one node block, both scopes (defaults filled in); return (scenario, node options),
    each canonical.  Raises :class:`ParameterError` naming the parameter and the rule."""
    known = params_for(node)
    for name in values:
        if name not in known:
            raise unknown_parameter(name, node)
    merged = defaults(node, None)
    merged.update(values)
    merged["joints"] = validate_value("joints", merged["joints"], None)
    n = len(merged["joints"])
    out = {name: validate_value(name, merged[name], n) for name in known}
    check_cross_rules(out)
    scenario = {name: v for name, v in out.items() if known[name].scope == "scenario"}
    options = {name: v for name, v in out.items() if known[name].scope == "node"}
    return scenario, options


def validate_params(node: str, values: Mapping[str, Any]) -> Dict[str, Any]:
    """Validate a node block (defaults filled in); return its scenario parameters, canonical.

    Node-scope values (``timing.*``, ``output.*``, ...) are checked too, so a file
    that passes here also starts the ROS nodes, but they are not returned: they
    change how a node runs, not the run.
    """
    return validate_block(node, values)[0]


# --------------------------------------------------------------------------- params files

def _flatten(prefix: str, tree: Any, out: Dict[str, Any]) -> None:
    if isinstance(tree, dict):
        for key, sub in tree.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), sub, out)
    else:
        out[prefix] = tree


class _RclLoader(SAFE_LOADER):
    """PyYAML's safe loader, reading numbers as rcl's params-file parser does.

    PyYAML follows YAML 1.1, where ``1e3`` (no dot) is a string; rcl reads it
    with strtod, as a double.  One extra implicit float resolver makes the
    offline tools see the same types the nodes get.
    """


_RclLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def read_yaml_file(path: str) -> Any:
    """The parsed YAML document; a missing file or malformed YAML is a one-line ConfigFileError."""
    if not os.path.exists(path):
        raise ConfigFileError(f"{path}: no such file")
    try:
        with open(path, "r", encoding="utf-8") as stream:
            return yaml.load(stream, Loader=_RclLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigFileError(f"{path}: malformed YAML{where}: {problem}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigFileError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None


def check_output_file(name: str, path: str) -> None:
    """An output file must be creatable: a node's (``output.series``) checked at start-up, a command's
    (``--json``, ``--out``) before any work, not found out at the end.

    The offline tools validate node options without writing them, so only the nodes check those.
    A probe file is created and removed, so a read-only filesystem is caught even as root.
    """
    command_option = name.startswith("--")
    # a node option (output.series) may be empty, which writes nothing; a command's --option (None when not given)
    # names a file: an empty one would be dropped silently, or written as a hidden ".png" in the current directory
    rule = ("must be a file in an existing, writable directory" if command_option
            else "must be empty or a file in an existing, writable directory")
    if path is None or (not path and not command_option):
        return
    if not path or "\0" in path:
        raise ParameterError(f"{name}: {path!r} is not a file name, rule: {rule}")
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path) or path.endswith(os.sep):
        raise ParameterError(f"{name}: {path} is a directory, rule: {rule}")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ParameterError(f"{name}: {path} exists and is not writable, rule: {rule}")
    if not os.path.isdir(parent):
        raise ParameterError(f"{name}: directory {parent} does not exist, rule: {rule}")
    problem = _not_writable(parent)
    if problem:
        raise ParameterError(f"{name}: directory {parent} is not writable ({problem}), rule: {rule}")


FIGURE_FORMATS = ("png", "pdf")  # what the package's figures are drawn as


def check_figure_file(name: str, path: Optional[str]) -> None:
    """A figure a command writes: a creatable file (:func:`check_output_file`) named .png or .pdf (matplotlib
    takes the format from the extension, and refused ``x.txt`` only after the work was done)."""
    check_output_file(name, path)
    if path is None:
        return
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in FIGURE_FORMATS:
        raise ParameterError(f"{name}: {path} is {'.' + ext if ext else 'without an extension'}, rule: a .png or "
                             ".pdf file")


def check_output_dir(name: str, path: str, rule: str = "must be a directory that exists or can be created, "
                                                        "and is writable") -> None:
    """An output directory a command will create or fill: it is one, or the nearest existing folder above it is
    a writable directory.  Checked before any work starts; nothing is created."""
    if not path or "\0" in path:
        raise ParameterError(f"{name}: {path!r} is not a directory name, rule: {rule}")
    path = os.path.abspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ParameterError(f"{name}: {path} exists and is not a directory, rule: {rule}")
    parent = path
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ParameterError(f"{name}: {parent} is not a directory, rule: {rule}")
    problem = _not_writable(parent)
    if problem:
        raise ParameterError(f"{name}: directory {parent} is not writable ({problem}), rule: {rule}")


def _not_writable(directory: str) -> str:
    """Why a file cannot be created in ``directory`` ('' if it can).  A probe file is created and removed, so
    a read-only filesystem is caught even as root."""
    try:
        import tempfile
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".blfanbg_write_test_"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return ""


def check_uniform_arrays(path: str, doc: Any) -> None:
    """rcl's rule for params files: an array holds one type, so ``[20.0, 20]`` is refused.

    rcl says only "Sequence should be of same type ... at line_num N"; this names the parameter.
    Only the integer/double mix is reported here (the common slip); any other mix is left to rcl,
    whose typing of strings and booleans differs in details from YAML's.
    """
    if not isinstance(doc, dict):
        return
    for key, body in doc.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
            continue
        flat: Dict[str, Any] = {}
        _flatten("", body["ros__parameters"], flat)
        for name, value in flat.items():
            if not isinstance(value, list):
                continue
            integers = any(isinstance(v, int) and not isinstance(v, bool) for v in value)
            if integers and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value) \
                    and any(isinstance(v, float) for v in value):
                raise ConfigFileError(f"{path}: {key}: {name}: {value!r} mixes double and "
                                      "integer, rule: an array holds one type (write every double with a decimal "
                                      "point, 20.0 not 20)")


_NODE_KEY = re.compile(r"^/?(?:[A-Za-z0-9_]+|\*\*?)(?:/(?:[A-Za-z0-9_]+|\*\*?))*$")


def node_fqn(node: str, namespace: str = "/") -> str:
    """The fully qualified name of a node (``sim`` or ``controller``) in ``namespace``: ``/blfanbg_sim``."""
    return namespace.rstrip("/") + "/" + NODE_NAMES[node]


def block_matches(key: Any, fqn: str) -> bool:
    """Whether a params-file block ``key`` applies to the node ``fqn``, as rcl decides it.

    rclpy (``_populate_node_parameters_from_rcl_params``) puts a ``/`` in front of a
    key without one, turns each ``/*`` into ``(/\\w+)`` (so ``/**`` becomes
    ``(/\\w+)*``) and applies the block if the regex matches the whole name.
    """
    name = str(key)
    if not name.startswith("/"):
        name = "/" + name
    return re.fullmatch(name.replace("/*", r"(/\w+)"), fqn) is not None


def names_node(key: Any, fqn: str) -> bool:
    """Whether a block ``key`` is the node's own block: it applies to ``fqn`` and ends in the node's name
    (``blfanbg_sim``, ``/blfanbg_sim``, ``/**/blfanbg_sim``), not in a wildcard (``/**``, ``/*``)."""
    return str(key).rstrip("/").split("/")[-1] == fqn.split("/")[-1] and block_matches(key, fqn)


def namespaced_key(key: Any, namespace: str) -> Any:
    """A params-file block key as a node in ``namespace`` reads it: a bare node name (``blfanbg_sim``) put in
    the namespace (``/arm/blfanbg_sim``); keys that say where they apply (``/...``, ``/**``, ``ns/node``) kept."""
    if namespace == "/" or not isinstance(key, str) or "/" in key or "*" in key:
        return key
    return f"{namespace}/{key}"


def missing_node_block(paths: Sequence[str], fqn: str) -> Optional[ConfigFileError]:
    """The error for params files none of which has a block of the node ``fqn``'s own (None if one has).

    A bare key (``blfanbg_sim:``) counts for the node in any namespace: the nodes hand rcl a copy of each
    file with bare keys put in their namespace (ros/runtime.py namespaced_block_keys)."""
    namespace = fqn.rsplit("/", 1)[0] or "/"
    blocks = [namespaced_key(key, namespace)
              for path in paths if read_yaml_file(path) is not None for key, _ in params_file_blocks(path)]
    if any(names_node(key, fqn) for key in blocks):
        return None
    return ConfigFileError(f"{', '.join(paths)}: no {fqn.split('/')[-1]} block, rule: a params file names each node "
                           "it configures (a wildcard block such as /** holds only what the nodes share); without "
                           "one the node would run on its defaults")


def params_file_blocks(path: str) -> List[Tuple[str, Dict[str, Any]]]:
    """The blocks of a ROS 2 params file in file order: [(key, flat parameters)], each checked for form.

    An empty file, a node key rcl would refuse, a block without ``ros__parameters`` or with one
    that is empty or not a mapping is a one-line :class:`ConfigFileError`.
    """
    doc = read_yaml_file(path)
    rule = f"a ROS 2 params file has a block for each node ({', '.join(NODE_NAMES.values())})"
    if doc is None:
        raise ConfigFileError(f"{path}: empty file, rule: {rule}")
    check_uniform_arrays(path, doc)
    if not isinstance(doc, dict):
        raise ConfigFileError(f"{path}: not a ROS 2 params file (expected a mapping of node names)")
    out = []
    for key, body in doc.items():
        if not _NODE_KEY.match(str(key)):
            raise ConfigFileError(f"{path}: block {key!r} is not a node name, rule: names of letters, digits and "
                                  "'_' separated by '/', or the wildcards * and **")
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ConfigFileError(f"{path}: block {key!r} has no ros__parameters")
        if body["ros__parameters"] is None:
            raise ConfigFileError(f"{path}: block {key!r}: ros__parameters is empty, rule: a mapping of parameter "
                                  "names to values (rcl refuses an empty one)")
        if not isinstance(body["ros__parameters"], dict):
            raise ConfigFileError(f"{path}: block {key!r}: ros__parameters is {body['ros__parameters']!r}, "
                                  f"rule: a mapping of parameter names to values")
        flat: Dict[str, Any] = {}
        _flatten("", body["ros__parameters"], flat)
        out.append((str(key), flat))
    return out


def read_params_file(path: str, namespace: str = "/") -> Dict[str, Dict[str, Any]]:
    """Read a ROS 2 params file; return the raw flat parameters each node gets from it.

    The merge is rclpy's: every block whose key matches the node's fully qualified
    name (``blfanbg_sim``, ``/blfanbg_sim``, ``/**``, ``/*``, ``/**/blfanbg_sim``) is
    applied in file order, a later value replacing an earlier one.  So a node block
    written after ``/**:`` overrides it (the shipped configs' layout).

    Every parameter a block gives a node must be one that node declares (the node
    refuses any other at start-up), so a wildcard block holds only what both share.
    """
    blocks: Dict[str, Dict[str, Any]] = {"sim": {}, "controller": {}}
    for key, flat in params_file_blocks(path):
        targets = [n for n in NODE_NAMES if block_matches(key, node_fqn(n, namespace))]
        if not targets:
            if key.rstrip("/").split("/")[-1] in (*NODE_NAMES.values(), "*", "**"):
                continue  # one of our nodes in another namespace: rclpy leaves it out too
            raise ConfigFileError(f"{path}: unknown node block {key!r}; expected {', '.join(NODE_NAMES.values())} or /**")
        for target in targets:
            known = params_for(target)
            for name, value in flat.items():
                if name not in known and len(targets) > 1:  # a node's own block: validate_block names the node
                    raise ParameterError(f"{path}: {key}: {unknown_parameter(name, target)}, rule: a block that "
                                         "matches both nodes holds only what both declare")
                blocks[target][name] = value
    return blocks


def load_params_file(path: str) -> Dict[str, Dict[str, Any]]:
    """Read and validate both node blocks; return ``{"sim": {...}, "controller": {...}}``.

    A file without a block of each node's own is refused (after the values are checked,
    so a broken value is named first): that node would otherwise run on its defaults.
    """
    blocks = read_params_file(path)
    out = {}
    for node, values in blocks.items():
        try:
            out[node] = validate_params(node, values)
        except ParameterError as exc:
            raise ParameterError(f"{path}: {NODE_NAMES[node]}: {exc}") from None
    for node in NODE_NAMES:
        missing = missing_node_block([path], node_fqn(node))
        if missing:
            raise missing
    for name in ("joints", "dt"):
        if out["sim"][name] != out["controller"][name]:
            raise ParameterError(f"{path}: {name}: blfanbg_sim has {out['sim'][name]!r} but blfanbg_controller has "
                                 f"{out['controller'][name]!r}, rule: both nodes must agree")
    return out


class NoAliasDumper(yaml.SafeDumper):
    """yaml.SafeDumper without anchors and aliases, which rcl's params parser refuses."""

    def ignore_aliases(self, data):
        return True


def write_overrides_file(path: str, overrides: Mapping[str, Mapping[str, Any]]) -> str:
    """Write ``{"sim": {name: value}, "controller": {...}}`` as a params file of node blocks; return path.

    rcl files a ``-p name:=value`` under ``/**``, and a node's own block in a params file wins over
    ``/**``, so ``-p controller.type:=smc`` is silently beaten by the ``controller: {type: ...}`` of
    the config's ``blfanbg_controller`` block.  A second ``--params-file`` with the node's own block,
    given after the config, does override it (later files win for the same node).  Each value is
    checked against that node's schema first.
    """
    doc = {}
    for node, values in overrides.items():
        block = {}
        for name, value in values.items():
            if name == "use_sim_time" and isinstance(value, bool):  # every rclpy node's own parameter
                block[name] = value
                continue
            if name not in params_for(node):
                raise unknown_parameter(name, node)
            block[name] = validate_value(name, value, None)  # canonical: a double stays a double in YAML
        if block:
            doc[NODE_NAMES[node]] = {"ros__parameters": block}
    with open(path, "w") as f:
        yaml.dump(doc, f, Dumper=NoAliasDumper, default_flow_style=False, sort_keys=True)
    return path


# --------------------------------------------------------------------------- docs

def render_docs() -> str:
    """Markdown reference generated from the schema (docs/parameters.md)."""
    lines = ["# Parameters", "",
             "Generated from `blfanbg_ros/core/params_schema.yaml` by `blfanbg docs`; do not edit by hand.", "",
             "Per-joint arrays have one element per entry of `joints`. Doubles must be written with a decimal point",
             "(`1.0`, not `1`), as rclpy requires.", ""]
    headings = {"scenario": "Scenario", "node": "How the node runs (node scope)"}
    for node, full in NODE_NAMES.items():
        lines += [f"## `{full}`", ""]
        for scope in SCOPES:
            lines += [f"### {headings[scope]}", ""]
            if scope == "node":
                lines += ["Timing, outputs and watchdogs of the ROS node. `blfanbg simulate` and the other offline",
                          "tools validate these and ignore them; a run's params hash does not cover them.", ""]
            lines += ["| name | type | default | unit | rules | read-only | description |",
                      "|---|---|---|---|---|---|---|"]
            for p in params_for(node, scope).values():
                rules = ", ".join(f"`{r}{list(a) if a else ''}`" for r, a in p.validation) or "-"
                default = yaml.safe_dump(p.default, default_flow_style=True, width=10_000).strip()
                default = default.removesuffix("...").strip()
                lines.append(f"| `{p.name}` | {p.type} | `{default}` | {p.unit or '-'} | {rules} | "
                             f"{'yes' if p.read_only else 'no'} | {p.description} |")
            lines.append("")
    lines += ["## Cross-field rules", ""]
    lines += [f"- {title}" for title, _ in CROSS_RULES]
    lines += ["- both blocks agree on `joints` and `dt`",
              "- the initial position lies strictly inside [y_min(0), y_max(0)]", ""]
    from blfanbg_ros.core.urdf import EXAMPLE_ROBOTS
    lines += ["## `arm.urdf` robot names", "",
              "The robots of the example-robot-data package (PyPI) that `arm.urdf` accepts by name (their URDFs are "
              "looked up on disk when used):",
              "", ", ".join(f"`{name}`" for name in sorted(EXAMPLE_ROBOTS)) + ".", ""]
    return "\n".join(lines)
