"""An rclpy node inside the test process, on the ros_env fixture's domain.

Tests use it to talk to the node processes they start: parameter services,
publishing stand-in messages, and collecting what the nodes publish.  It
has its own rclpy Context (no signal handlers, so pytest keeps Ctrl-C) and is
shut down by the context manager.
"""

from __future__ import annotations

import os
import tempfile
import time
from typing import Callable, Dict, List

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


class Probe:
    def __init__(self, name: str = "test_probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ spinning

    def spin_until(self, condition: Callable[[], bool], timeout: float, procs=()) -> bool:
        """Spin until ``condition()`` or ``timeout`` s; fail early if a watched process died."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            for proc in procs:
                if proc.poll() is not None:
                    out, err = proc.communicate()
                    raise AssertionError(f"process exited with {proc.returncode} while waiting:\n{err[-3000:]}")
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def wait(self, future, timeout: float = 10.0):
        if not self.spin_until(future.done, timeout):
            raise AssertionError("no answer from the service")
        return future.result()

    def call(self, make_request: Callable, timeout: float = 20.0, retry_every: float = 2.0):
        """Call a service, sending the request again while it goes unanswered.

        A request sent right after the service shows up can be lost (the
        server's request reader has not matched our writer yet, and it is
        volatile); every request here is idempotent, so it is simply repeated.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            future = make_request()
            if self.spin_until(future.done, min(retry_every, max(0.0, deadline - time.monotonic()))):
                return future.result()
        raise AssertionError("no answer from the service")

    # ------------------------------------------------------------------ parameters

    def parameter_client(self, node_name: str, procs=(), timeout: float = 20.0) -> AsyncParameterClient:
        client = AsyncParameterClient(self.node, node_name)
        if not self.spin_until(client.services_are_ready, timeout, procs):
            raise AssertionError(f"parameter services of {node_name} did not appear")
        return client

    def get_parameters(self, client: AsyncParameterClient, names: List[str]) -> Dict[str, object]:
        response = self.call(lambda: client.get_parameters(names))
        return {name: parameter_value_to_python(v) for name, v in zip(names, response.values)}

    def set_parameters(self, client: AsyncParameterClient, values: Dict[str, object]):
        params = [Parameter(name, value=value) for name, value in values.items()]
        return self.call(lambda: client.set_parameters_atomically(params)).result

    def describe(self, client: AsyncParameterClient, names: List[str]):
        return self.call(lambda: client.describe_parameters(names)).descriptors

    # ------------------------------------------------------------------ topics

    def collect(self, msg_type, topic: str, qos=10) -> List:
        received: List = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def wait_matched(self, endpoint, timeout: float = 20.0, procs=()) -> None:
        count = getattr(endpoint, "get_subscription_count", None) or endpoint.get_publisher_count
        if not self.spin_until(lambda: count() > 0, timeout, procs):
            raise AssertionError(f"{endpoint.topic_name}: never matched")


def steps(states, dt: float = 1e-4) -> List[int]:
    """The distinct steps of received JointStates, in arrival order (a lockstep simulator re-sends an
    unanswered state, so one step can arrive more than once)."""
    out: List[int] = []
    for m in states:
        k = round((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) / (dt * 1e9))
        if not out or out[-1] != k:
            out.append(k)
    return out


def first_of_step(states, k: int, dt: float = 1e-4):
    """The first received JointState of step k."""
    return next(m for m in states if steps([m], dt) == [k])


def wait_exit(proc, timeout: float = 60.0, after: str = ""):
    """Wait for a node process to exit (by itself, or ``after`` a signal); return (returncode, stdout, stderr).
    One that does not fails with its stacks (conftest.hung_process_report)."""
    import subprocess

    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        from conftest import hung_process_report
        raise AssertionError(hung_process_report(proc, f"no exit within {timeout:g} s{after}")) from None
    return proc.returncode, out, err


def stop(proc, timeout: float = 10.0, sig: int = None):
    """Signal a node process (its own group; SIGINT unless ``sig``) and wait; return (returncode, stdout, stderr)."""
    import os
    import signal

    sig = signal.SIGINT if sig is None else sig
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    return wait_exit(proc, timeout, f" after signal {sig}")


def command(label: str, torque, session: str = "") -> Float64MultiArray:
    """An effort command as a controller sends it: ``label`` in layout.dim[0] (``step:<k>``, ``watchdog``), then
    the session label as dim[1] if given (core.command_gate)."""
    msg = Float64MultiArray(data=list(torque))
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(msg.data), stride=len(msg.data))]
    if session:
        msg.layout.dim.append(MultiArrayDimension(label=session, size=1, stride=1))
    return msg


def ros_args(config: str, **params) -> List[str]:
    """``--ros-args --params-file CONFIG --params-file OVERRIDES``: ``params`` (``timing__mode="lockstep"``)
    as the node's own block in a second params file, so they win over the config's node block as they would
    not as ``-p`` (rcl files a ``-p`` under ``/**``).  Each goes to the node(s) whose schema declares it."""
    import yaml

    from blfanbg_ros.core import schema
    args = ["--ros-args", "--params-file", config]
    if params:
        over = {node: {} for node in schema.NODE_NAMES}
        for name, value in params.items():
            name = name.replace("__", ".")
            nodes = [n for n in over if name in schema.params_for(n) or name == "use_sim_time"]
            if isinstance(value, str):  # read as rcl reads a -p value: YAML ("[a, b]" is a list)
                value = yaml.safe_load(value) if value else value
            for node in nodes:
                over[node][name] = value
            if not nodes:  # a name no node declares (a test of the refusal) still reaches the node, as -p
                args += ["-p", f"{name}:={_ros_value(value)}"]
        fd, path = tempfile.mkstemp(prefix="overrides_", suffix=".yaml", dir=_overrides_dir())
        with os.fdopen(fd, "w") as f:  # as written, unchecked: a test may hand a node a value it must refuse
            yaml.dump({schema.NODE_NAMES[n]: {"ros__parameters": v} for n, v in over.items() if v}, f,
                      Dumper=schema.NoAliasDumper)  # rcl refuses YAML aliases
        args += ["--params-file", path]
    return args


def _ros_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


_OVERRIDES = []


def _overrides_dir() -> str:
    """One temporary folder for every override file of this test process, removed when it exits."""
    if not _OVERRIDES:
        _OVERRIDES.append(tempfile.TemporaryDirectory(prefix="blfanbg_overrides_"))
    return _OVERRIDES[0].name


