"""``blfanbg echo TOPIC``: print a topic's messages as YAML, like ``ros2 topic echo``.

For machines without ros2cli and rosidl_runtime_py.  The type comes from the
ROS graph (or ``--type pkg/msg/Type``) and is imported from the installed
interface packages; each message is printed the way ``ros2 topic echo`` does:
fields in declaration order, block-style YAML (one ``- value`` line per array
element), strings and arrays longer than ``--truncate-length`` (128) cut with
``...``, and ``---`` after every message.  The subscription's QoS follows the
publishers' (reliable / transient-local only if every publisher offers it).
A relative TOPIC is resolved in ``--namespace`` (``blfanbg echo joint_states
--namespace /arm`` reads ``/arm/joint_states``), as a node in that namespace
would resolve it; an absolute one is read as given.
"""

from __future__ import annotations

import array
import importlib
import os
import sys
import time
from collections import OrderedDict
from typing import Any, Optional

import yaml

DEFAULT_TRUNCATE_LENGTH = 128


class EchoError(ValueError):
    """The topic or its type cannot be resolved; the message says why."""


def add_arguments(p) -> None:
    p.add_argument("topic", help="topic name, e.g. /joint_states")
    p.add_argument("--type", dest="msg_type", metavar="pkg/msg/Type",
                   help="message type (default: discovered from the ROS graph)")
    p.add_argument("--namespace", metavar="NS", default="/",
                   help="resolve a relative TOPIC in namespace NS (default /), like a node run with -r __ns:=NS")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, metavar="N", help="print N messages and exit")
    p.add_argument("--wait", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the topic to appear when its type is discovered (default 10)")
    p.add_argument("--truncate-length", type=int, default=DEFAULT_TRUNCATE_LENGTH, metavar="N",
                   help=f"cut strings and arrays longer than N (default {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--full-length", action="store_true", help="never cut strings or arrays")
    p.add_argument("--no-arr", action="store_true", help="print array sizes instead of their contents")
    p.add_argument("--no-str", action="store_true", help="print string lengths instead of their contents")
    p.add_argument("--flow-style", action="store_true", help="print arrays inline ([1.0, 2.0])")


# --------------------------------------------------------------------------- message -> YAML

def message_class(type_name: str):
    """Import ``pkg/msg/Type`` (or ``pkg/Type``) from the installed interface packages."""
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise EchoError(f"{type_name}: not a message type; expected pkg/msg/Type")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise EchoError(f"{type_name}: interface package {package!r} is not installed") from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise EchoError(f"{type_name}: {package}.{kind} has no message {name!r}")
    return cls


def _array_summary(field_type: str, length: int) -> str:
    """What --no-arr prints: '<sequence type: double, length: 2>' or '<array type: double[9]>'."""
    if field_type.startswith("sequence<"):
        inner = field_type[len("sequence<"):].rstrip(">").split(",")[0]
        return f"<sequence type: {inner}, length: {length}>"
    return f"<array type: {field_type}>"


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types") and not isinstance(value, type)


def _convert(value: Any, field_type: Optional[str], truncate: Optional[int], no_arr: bool, no_str: bool) -> Any:
    """One field value in the plain Python form rosidl_runtime_py gives it."""
    if isinstance(value, bytes):  # byte fields: shown as characters, like rosidl_runtime_py
        text = "".join(chr(c) for c in value)
        return text[:truncate] + "..." if truncate is not None and len(text) > truncate else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:truncate] + "..." if truncate is not None and len(value) > truncate else value
    if _is_message(value):
        return message_to_ordereddict(value, truncate_length=truncate, no_arr=no_arr, no_str=no_str)
    try:
        import numpy
        if isinstance(value, numpy.generic):
            return value.item()
        is_ndarray = isinstance(value, numpy.ndarray)
    except ImportError:  # pragma: no cover - numpy ships with the interfaces
        is_ndarray = False
    if isinstance(value, (list, tuple, array.array)) or is_ndarray:
        if no_arr and field_type is not None:
            return _array_summary(field_type, len(value))
        items = list(value)
        cut = truncate is not None and len(items) > truncate
        if cut:
            items = items[:truncate]
        items = [_convert(v, None, truncate, no_arr, no_str) for v in items]
        return items + ["..."] if cut else items
    return value


def message_to_ordereddict(msg: Any, *, truncate_length: Optional[int] = DEFAULT_TRUNCATE_LENGTH,
                           no_arr: bool = False, no_str: bool = False) -> "OrderedDict[str, Any]":
    """The message's fields, in .msg order, as an OrderedDict of plain values."""
    out: "OrderedDict[str, Any]" = OrderedDict()
    for name, field_type in msg.get_fields_and_field_types().items():
        out[name] = _convert(getattr(msg, name), field_type, truncate_length, no_arr, no_str)
    return out


class _EchoDumper(yaml.SafeDumper):
    """Dumps OrderedDict as a plain mapping in insertion order (as ros2 topic echo does)."""


def _represent_ordereddict(dumper, data):
    return dumper.represent_mapping("tag:yaml.org,2002:map", list(data.items()))


_EchoDumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg: Any, *, truncate_length: Optional[int] = DEFAULT_TRUNCATE_LENGTH, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """The YAML ``ros2 topic echo`` prints for one message (without the ``---``)."""
    data = message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.dump(data, Dumper=_EchoDumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)


# --------------------------------------------------------------------------- graph

def _topic_type(node, topic: str, wait_s: float) -> str:
    deadline = time.monotonic() + wait_s
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types:
            if len(types) > 1:
                raise EchoError(f"{topic}: published with several types {types}; choose one with --type")
            return types[0]
        if time.monotonic() >= deadline:
            raise EchoError(f"{topic}: no such topic on the ROS graph after {wait_s:g} s "
                            f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}); give its type with --type "
                            "to wait for it")
        time.sleep(0.05)


def _qos_for(node, topic: str):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    publishers = node.get_publishers_info_by_topic(topic)
    reliable = bool(publishers) and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                       for p in publishers)
    if not publishers:
        reliable = True
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def full_topic_name(topic: str, namespace: str = "/") -> str:
    """``topic`` as given if absolute, else under ``namespace`` (the ROS name resolution rule)."""
    from blfanbg_ros.core.topics import check_namespace
    ns = check_namespace(namespace, "--namespace")
    if topic.startswith("/"):
        return topic
    return ("" if ns == "/" else ns) + "/" + topic


def run(args) -> int:
    limit = 1 if args.once else args.count
    if limit is not None and limit < 1:
        print(f"blfanbg echo: error: --count: {limit}, rule: must be >= 1", file=sys.stderr)
        return 2
    truncate = None if args.full_length else args.truncate_length
    try:
        topic = full_topic_name(args.topic, args.namespace)
    except ValueError as exc:
        print(f"blfanbg echo: error: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: KeyboardInterrupt
    node = None
    printed = 0
    try:
        node = rclpy.create_node(f"blfanbg_echo_{os.getpid()}", context=context, start_parameter_services=False)
        type_name = args.msg_type or _topic_type(node, topic, args.wait)
        cls = message_class(type_name)

        def on_message(msg) -> None:
            nonlocal printed
            if limit is not None and printed >= limit:
                return
            sys.stdout.write(message_to_yaml(msg, truncate_length=truncate, no_arr=args.no_arr,
                                             no_str=args.no_str, flow_style=args.flow_style))
            sys.stdout.write("---\n")
            sys.stdout.flush()
            printed += 1

        node.create_subscription(cls, topic, on_message, _qos_for(node, topic))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while limit is None or printed < limit:
            executor.spin_once(timeout_sec=0.1)
    except EchoError as exc:
        print(f"blfanbg echo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    except BrokenPipeError:  # `blfanbg echo ... | head`
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0
