"""``blfanbg_controller``: BLF-ANBG (or a baseline) as a ROS 2 node (wraps simulation.ControllerRunner).

For every ``/joint_states`` message it computes the torque for the state's
instant and publishes, in this order:

* ``/effort_controller/commands`` (std_msgs/Float64MultiArray): exactly
  ``ControlOutput.tau_sat``, one value per entry of ``joints``;
* the stamped JointState diagnostics of ``topics.FIELDS`` (reference, bounds,
  error, gains, network estimate, torque), stamped with the state's stamp.

The control time is the simulator's t_k = k * dt exactly: k is recovered as
round(t_stamp / dt).  Joint states are matched by joint *name* (any order is
remapped); a message that lacks a joint, has position/velocity arrays of the
wrong length or a non-finite value is dropped with a throttled warning, and a
non-finite torque is never published.  A repeated stamp gets the same command
again without stepping the controller; a stamp earlier than the last one
(simulator restarted) resets the controller's state.

``use_sim_time`` defaults to true here (the simulator publishes /clock); it
only affects the node's own clock (diagnostic stamps), never the control time.

Gains and the other non-read-only parameters can change at run time
(``ros2 param set``): the controller is rebuilt from the new values and its
adaptive state (network weights, previous e2 / x2d / torque) is carried over.
"""

from __future__ import annotations

import math
import sys
import time
from types import SimpleNamespace
from typing import Dict, List, Optional, Sequence, Tuple

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from . import topics
from .controllers import Controller
from .ros_params import NodeParam, ParameterGuard, declare_schema_parameters, parameter_overrides
from .ros_runtime import LATEST, PUBLISHED, StampedJointState, StopSignal, make_executor, spin, step_of_stamp
from .run_series import CONTROLLER_COLUMNS, SeriesBuffer
from .schema import ParameterError
from .simulation import ControllerRunner

NODE_NAME = "blfanbg_controller"

CONTROLLER_NODE_PARAMS = (
    NodeParam("output.series", "string", "",
              "If set, a .npz file written at exit with what the controller computed for every state (blfanbg "
              "bringup computes its metrics from it)."),
    NodeParam("output.diagnostic_topics", "bool", True,
              "Publish the stamped JointState diagnostics (reference, bounds, error, gains, network estimate, "
              "torque) for every state; false publishes only the command.", read_only=False),
    NodeParam("timing.listeners", "integer", 0,
              "Subscribers besides the simulator (a recorder) that must be matched on the command and every "
              "diagnostic topic before the first command is sent (blfanbg bringup --record: 1).",
              rules=(("gt_eq<>", (0,)),)),
    NodeParam("executor", "string", "events",
              "events (rclpy.experimental.EventsExecutor) or single_threaded.",
              rules=(("one_of<>", (["events", "single_threaded"],)),)),
)


class JointStateRejected(ValueError):
    """A /joint_states message the controller cannot use; the message says why."""


def reset_attributes(controller: Controller) -> Tuple[str, ...]:
    """Names of the attributes ``controller.reset()`` assigns: its adaptive state.

    Runs the class's ``reset`` against a stand-in holding a copy of the
    instance's attributes, whose methods are the class's bound to the stand-in
    and whose assignments are recorded, so nothing of the controller changes.
    """
    cls = type(controller)
    assigned: List[str] = []

    class Recorder(SimpleNamespace):
        def __setattr__(self, name, value):
            assigned.append(name)
            super().__setattr__(name, value)

        def __getattr__(self, name):  # not in the copied instance dict: a class attribute
            attr = getattr(cls, name)
            if isinstance(attr, property):
                return attr.fget(self)
            return attr.__get__(self, cls) if hasattr(attr, "__get__") else attr

    probe = Recorder(**vars(controller))
    assigned.clear()
    cls.reset(probe)
    return tuple(dict.fromkeys(assigned))


def carry_state(old: Controller, new: Controller) -> bool:
    """Copy ``old``'s adaptive state into ``new`` if they are the same kind; return whether it was."""
    if type(new) is not type(old) or new.name != old.name:
        return False
    for attr in reset_attributes(old):
        setattr(new, attr, getattr(old, attr))
    return True


def retuned_runner(old: ControllerRunner, params: Dict) -> Tuple[ControllerRunner, bool]:
    """A ControllerRunner built from ``params`` (gains, reference, bounds, limits) that continues
    ``old``'s controller state (network weights, previous e2, x2d and torque); returns it and
    whether the state was carried over (False: the new controller starts from its initial state)."""
    new = ControllerRunner(params)
    try:
        carried = carry_state(old.controller, new.controller)
    except Exception:  # noqa: BLE001 - a controller whose reset() the stand-in cannot run
        new = ControllerRunner(params)
        carried = False
    return new, carried


class ControllerNode(Node):
    """The controller: joint states in, saturated torque and diagnostics out."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self.params, self.options = declare_schema_parameters(self, "controller", CONTROLLER_NODE_PARAMS)
        except ParameterError:
            self.destroy_node()
            raise
        if "use_sim_time" not in parameter_overrides(self):
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.guard = ParameterGuard("controller", self.params, CONTROLLER_NODE_PARAMS)
        self.exit_code = 0
        self.done = False  # the controller runs until it is stopped
        self.executor_kind = self.options["executor"]
        self.runner = ControllerRunner(self.params)
        self.joints: List[str] = list(self.params["joints"])
        self.n = len(self.joints)
        self.dt = self.params["dt"]  # s
        self.diagnostic_topics = self.options["output.diagnostic_topics"]

        self.command_pub = self.create_publisher(Float64MultiArray, topics.COMMANDS, PUBLISHED)
        self.command_msg = Float64MultiArray()
        self.outputs = {name: StampedJointState(self.create_publisher(JointState, name, PUBLISHED), self.joints)
                        for name in (topics.REFERENCE, topics.BOUNDS_LOWER, topics.BOUNDS_UPPER, topics.ERROR,
                                     topics.GAINS, topics.NETWORK, topics.TORQUE)}
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, PUBLISHED)
        self.series = SeriesBuffer(CONTROLLER_COLUMNS, self.n) if self.options["output.series"] else None

        self.index_cache: Dict[Tuple[str, ...], Tuple[int, ...]] = {}
        self.last_k: Optional[int] = None
        self.computed = 0
        self.dropped_states = 0
        self.non_finite_outputs = 0
        self.breached_steps = 0
        self.command_matched = False
        self.pending_command: Optional[List[float]] = None
        self.wall_start: Optional[float] = None
        self.cpu_start = 0.0
        self.last_compute_wall = 0.0

        self.state_sub = self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, LATEST)
        self.add_on_set_parameters_callback(self.guard.check)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics_timer = self.create_timer(1.0, self.publish_diagnostics, clock=wall)
        self.flush_timer = self.create_timer(0.01, self.flush_pending_command, clock=wall)
        self.get_logger().info(
            f"{self.runner.controller.name} for {self.n} joints {self.joints}, dt = {self.dt:g} s; "
            f"waiting for {topics.JOINT_STATES}")

    # ------------------------------------------------------------------ input

    def joint_order(self, names: Sequence[str]) -> Tuple[int, ...]:
        """Index into the message's arrays for each of our joints, by name."""
        key = tuple(names)
        order = self.index_cache.get(key)
        if order is None:
            where = {name: i for i, name in enumerate(key)}
            missing = [j for j in self.joints if j not in where]
            if missing:
                raise JointStateRejected(f"names {list(key)} lack joint(s) {missing}")
            if len(where) != len(key):
                raise JointStateRejected(f"names {list(key)} repeat a joint")
            order = tuple(where[j] for j in self.joints)
            if len(self.index_cache) < 16:
                self.index_cache[key] = order
        return order

    def measured_state(self, msg: JointState) -> Tuple[List[float], List[float]]:
        names, position, velocity = msg.name, msg.position, msg.velocity
        if len(position) != len(names) or len(velocity) != len(names):
            raise JointStateRejected(f"{len(names)} names but {len(position)} positions and {len(velocity)} "
                                     "velocities")
        if names == self.joints:
            q, dq = list(position), list(velocity)
        else:
            order = self.joint_order(names)
            q = [position[i] for i in order]
            dq = [velocity[i] for i in order]
        if not (all(map(math.isfinite, q)) and all(map(math.isfinite, dq))):
            raise JointStateRejected(f"non-finite value in q = {q} or dq = {dq}")
        return q, dq

    def on_state(self, msg: JointState) -> None:
        try:
            q, dq = self.measured_state(msg)
        except JointStateRejected as exc:
            self.dropped_states += 1
            self.get_logger().warning(f"{topics.JOINT_STATES}: dropped a state: {exc}", throttle_duration_sec=1.0)
            return
        stamp = msg.header.stamp
        k = step_of_stamp(stamp.sec, stamp.nanosec, self.dt)
        if self.last_k is not None and k <= self.last_k:
            if k == self.last_k:
                self.publish_command(self.command_msg.data.tolist())  # the same state again: same command
                return
            self.get_logger().warning(f"{topics.JOINT_STATES}: time went back from step {self.last_k} to {k}; "
                                      "a new run: resetting the controller's state (or is a second simulator "
                                      "running?)", throttle_duration_sec=1.0)
            self.runner.controller.reset()
            self.command_matched = False  # a new simulator: hold the first command until it is matched
            self.flush_timer.reset()
        self.last_k = k
        t = k * self.dt  # s, exactly the simulator's t_k
        ref, bnd, out = self.runner.compute(t, q, dq)
        tau_sat = out.tau_sat
        if not all(map(math.isfinite, tau_sat)):
            self.non_finite_outputs += 1
            self.get_logger().error(f"the controller produced a non-finite torque {tau_sat} at t = {t:.6g} s; "
                                    "not published", throttle_duration_sec=1.0)
            return
        self.publish_command(tau_sat)
        self.last_compute_wall = time.monotonic()
        if self.wall_start is None:
            self.wall_start = time.monotonic()
            self.cpu_start = time.process_time()
        self.computed += 1
        d = out.diag
        if d.breached:
            self.breached_steps += 1
        if self.diagnostic_topics:
            sec, nanosec = stamp.sec, stamp.nanosec
            o = self.outputs
            o[topics.TORQUE].publish(sec, nanosec, position=d.tau, effort=tau_sat)
            o[topics.REFERENCE].publish(sec, nanosec, ref.x_d, ref.dx_d, ref.ddx_d)
            o[topics.ERROR].publish(sec, nanosec, d.e1, d.de1, d.e2)
            o[topics.GAINS].publish(sec, nanosec, d.dk1, d.dk2, d.zeta)
            o[topics.NETWORK].publish(sec, nanosec, effort=d.f_hat)
            o[topics.BOUNDS_LOWER].publish(sec, nanosec, bnd.y_min, bnd.dy_min)
            o[topics.BOUNDS_UPPER].publish(sec, nanosec, bnd.y_max, bnd.dy_max)
        series = self.series
        if series is not None:
            series.k.append(k)
            c = series.columns
            c["q_d"].extend(ref.x_d)
            c["dq_d"].extend(ref.dx_d)
            c["ddq_d"].extend(ref.ddx_d)
            c["y_min"].extend(bnd.y_min)
            c["dy_min"].extend(bnd.dy_min)
            c["y_max"].extend(bnd.y_max)
            c["dy_max"].extend(bnd.dy_max)
            c["tau"].extend(d.tau)
            c["tau_sat"].extend(tau_sat)
            c["e2"].extend(d.e2)
            c["dk1"].extend(d.dk1)
            c["dk2"].extend(d.dk2)
            c["zeta"].extend(d.zeta)
            c["f_hat"].extend(d.f_hat)

    # ------------------------------------------------------------------ output

    def publish_command(self, tau_sat: List[float]) -> None:
        """Publish the command, or keep it until the simulator's subscription is matched.

        Until the command publisher has matched a subscription, a reliable
        message would be lost; the first command is held and sent by
        :meth:`flush_pending_command` as soon as the match appears.
        """
        self.command_msg.data = tau_sat
        if not self.command_matched:
            if not self.outputs_matched():
                self.pending_command = list(tau_sat)
                return
            self.command_matched = True
            self.flush_timer.cancel()
        self.command_pub.publish(self.command_msg)

    def outputs_matched(self) -> bool:
        """The simulator (plus ``timing.listeners``) on the command topic, the listeners on the others."""
        listeners = self.options["timing.listeners"]
        if self.command_pub.get_subscription_count() < 1 + listeners:
            return False
        return not listeners or all(o.publisher.get_subscription_count() >= listeners
                                    for o in self.outputs.values())

    def flush_pending_command(self) -> None:
        if self.command_matched:
            self.flush_timer.cancel()
            return
        if self.pending_command is not None and self.outputs_matched():
            self.command_matched = True
            self.flush_timer.cancel()
            self.command_msg.data = self.pending_command
            self.pending_command = None
            self.command_pub.publish(self.command_msg)

    def status(self) -> Dict[str, str]:
        # s, first to last command (not the idle time after the run)
        wall = self.last_compute_wall - self.wall_start if self.wall_start is not None else 0.0
        cpu = time.process_time() - self.cpu_start if self.wall_start is not None else 0.0  # s, all threads, to now
        return {
            "controller": self.runner.controller.name,
            "computed": str(self.computed),
            "last_step": str(self.last_k if self.last_k is not None else -1),
            "steps_per_second": f"{self.computed / wall:.1f}" if wall > 0 else "0",
            "dropped_states": str(self.dropped_states),
            "non_finite_outputs": str(self.non_finite_outputs),
            "barrier_breached_steps": str(self.breached_steps),
            "cpu_us_per_command": f"{1e6 * cpu / self.computed:.1f}" if self.computed else "0",
        }

    def publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, "running" if self.computed else "waiting for joint states"
        if self.breached_steps:
            level, message = DiagnosticStatus.WARN, f"barrier breached (|zeta| >= 1) at {self.breached_steps} steps"
        if self.dropped_states or self.non_finite_outputs:
            level = DiagnosticStatus.WARN
            message = f"{self.dropped_states} states dropped, {self.non_finite_outputs} non-finite torques withheld"
        status = DiagnosticStatus(level=level, name=f"{NODE_NAME}: control", message=message, hardware_id=NODE_NAME,
                                  values=[KeyValue(key=k, value=v) for k, v in self.status().items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)

    # ------------------------------------------------------------------ parameters

    def on_parameters_set(self, parameters) -> None:
        """Post-set: rebuild the controller from the accepted values, keeping its adaptive state."""
        changes, extras = self.guard.accepted(parameters)
        if "output.diagnostic_topics" in extras:
            self.diagnostic_topics = extras["output.diagnostic_topics"]
            self.options["output.diagnostic_topics"] = self.diagnostic_topics
        if not changes:
            return
        self.params = dict(self.guard.values)
        self.runner, carried = retuned_runner(self.runner, self.params)
        self.get_logger().info(f"parameters applied after step {self.last_k}: "
                               + ", ".join(f"{k} = {v}" for k, v in changes.items())
                               + ("" if carried else "; the controller's adaptive state was reset"))

    # ------------------------------------------------------------------ end

    def close(self) -> str:
        """Called once before destroy_node: writes the series file; returns the line to log."""
        s = self.status()
        path = self.options["output.series"]
        if path and self.series is not None:
            self.series.save(path, {"node": NODE_NAME, "joints": self.joints, "dt": self.dt,
                                    "controller": self.runner.controller.name, "computed": self.computed})
            self.series = None
        return (f"stopped: {s['computed']} commands ({s['steps_per_second']} /s, {s['cpu_us_per_command']} us CPU "
                f"each), {s['dropped_states']} states "
                f"dropped, {s['non_finite_outputs']} non-finite torques withheld, barrier breached at "
                f"{s['barrier_breached_steps']} steps")


def main(args=None) -> int:
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignal().install()
    node = None
    try:
        node = ControllerNode()
        executor = make_executor(node.executor_kind)
        spin(node, executor, stop)
    except ParameterError as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            summary = node.close()
            if summary:
                node.get_logger().info(summary)
            node.destroy_node()
        rclpy.try_shutdown()
    return node.exit_code if node is not None else 0


if __name__ == "__main__":
    sys.exit(main())
