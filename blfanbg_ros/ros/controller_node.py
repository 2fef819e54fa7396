"""``blfanbg_controller``: BLF-ANBG (or a baseline) as a ROS 2 node (wraps simulation.ControllerRunner).

For every ``/joint_states`` message it computes the torque for the state's
instant and publishes, in this order:

* ``/effort_controller/commands`` (std_msgs/Float64MultiArray): exactly
  ``ControlOutput.tau_sat``, one value per entry of ``joints``;
* the stamped JointState diagnostics of ``topics.FIELDS`` (reference, bounds,
  error, gains, network estimate, torque), stamped with the state's stamp.

The control time comes from ``timing.time_source`` (core/timeline.py, TimeBase):
``steps`` (default) is the simulator's t_k = k * dt exactly, k recovered as
round(t_stamp / dt); ``stamps`` is stamp - the run's first stamp with the
period of each step measured from the stamps (a ros2_control robot's
wall-clock stamps); ``clock`` is the node clock at arrival.  The kernel gets
the measured period of every step; a spacing beyond ``timing.max_dt`` is a
gap (counted on /diagnostics, ``blfanbg_controller: timing``): its step
restarts the difference quotients and uses the nominal dt.  Joint states are matched by joint *name* (any order is
remapped); a message that lacks a joint, has position/velocity arrays of the
wrong length or a non-finite value is dropped with a throttled warning, and a
non-finite torque is never published.  A repeated stamp, or one earlier than
the last, is dropped (``stale_stamp``); a stamp of step 0 after a later one
starts a new run (the controller's state reset) only once the simulator has
left; an unbroken stream of old stamps for ``stamp_rebase_timeout`` is
followed again (a new run if it began at step 0).  With ``stamps`` and
``timing.max_state_age`` > 0, a stamp that differs from the node clock at
arrival by more than that is dropped first (``old_stamp``; core.timeline.StampAge).

Lockstep re-send: every command names the state it answers,
``layout.dim[0].label = "step:<k>"`` (ros2_control's forward command
controllers read only ``data``).  A state identical to the last one answered
(same stamp, q and dq: the simulator re-sent it because our answer did not
arrive) is answered again with the same command, without a new control step,
and counted as ``repeated_states``; the simulator ignores an answer for a state
it is no longer waiting for.  Every kind of
rejected (or remapped) state is counted on /diagnostics
(``blfanbg_controller: input``).

Safety guards (docs/safety.md): the state watchdog (``state_timeout``,
``state_timeout_action``) publishes zero (or the last) torque while no valid
state arrives; a breached barrier and a first state outside
[y_min(0), y_max(0)] are logged and reported on /diagnostics
(``blfanbg_controller: barrier``); ``~/reset_network`` (std_srvs/Trigger)
sets the network weights back to ``network.initial_weight``.

Start-up handshake: the command publisher is created only once the
/joint_states subscription has matched a publisher, and a lockstep simulator
publishes state 0 only once it sees that publisher, so state 0 cannot reach us
before our subscription is matched (it would be lost: the subscription is
volatile).  The first command is held until the command publisher has matched
the simulator's subscription.

``use_sim_time`` follows the ROS convention, false unless set (``blfanbg
bringup`` and the launch file set it, as the simulator publishes /clock); it
affects the node's clock (diagnostic stamps, and the control time only with
``timing.time_source: clock``).  The state watchdog acts on wall time and
never touches the adaptive state: in lockstep a paused simulator resumes
with the next step, whose period is dt, so the computation is unchanged.

Gains and the other non-read-only parameters can change at run time
(``ros2 param set``): the controller is rebuilt from the new values and its
adaptive state (network weights, previous e2 / x2d / torque) is carried over.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from blfanbg_ros.core import topics
from blfanbg_ros.core.command_gate import SESSION_PARAMETER, new_session
from blfanbg_ros.core.controllers import Controller
from blfanbg_ros.ros.params import ParameterGuard, declare_schema_parameters
from blfanbg_ros.ros.runtime import (PUBLISHED, RECORDED, LogThrottle, StampedJointState, contract_names,
                                     loop_topic_qos, node_label, run_node, state_qos, step_of_stamp, wait_for_acks)
from blfanbg_ros.core.run_series import CONTROLLER_COLUMNS, SeriesBuffer
from blfanbg_ros.core.schema import ParameterError, check_output_file
from blfanbg_ros.core import timeline as TL
from blfanbg_ros.core import watchdog as WD
from blfanbg_ros.core.joint_map import INPUT_FAULTS, JointMap, JointMismatch, JointStateRejected, NameReport
from blfanbg_ros.core.timeline import StampAge, StampTimeline, TimeBase, one_command_in_flight
from blfanbg_ros.core.watchdog import StateWatchdog
from blfanbg_ros.core.warmup import warm_up
from blfanbg_ros.core.simulation import ControllerRunner

NODE_NAME = "blfanbg_controller"


def carry_state(old: Controller, new: Controller) -> bool:
    """Copy ``old``'s adaptive state into ``new`` if they are the same kind; return whether it was."""
    if new.name != old.name:
        return False
    new.load_state(old.state_dict())
    return True


def retuned_runner(old: ControllerRunner, params: Dict) -> Tuple[ControllerRunner, bool]:
    """A ControllerRunner built from ``params`` (gains, reference, bounds, limits) that continues
    ``old``'s controller state (network weights, previous e2, x2d and torque); returns it and
    whether the state was carried over (False: the new controller starts from its initial state)."""
    new = ControllerRunner(params)
    try:
        carried = carry_state(old.controller, new.controller)
    except ValueError:  # a state the new controller rejects (its shape changed): start it afresh
        new = ControllerRunner(params)
        carried = False
    return new, carried


class ControllerNode(Node):
    """The controller: joint states in, saturated torque and diagnostics out."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.shown = contract_names(self)  # full topic names (namespace, remaps) for log lines
        self.label = node_label(self)      # the node on /diagnostics (global): arm/blfanbg_sim in /arm
        try:
            self.params, self.options = declare_schema_parameters(self, "controller")
        except ParameterError:
            self.destroy_node()
            raise
        self.guard = ParameterGuard("controller", self.params)
        self.exit_code = 0
        self.done = False  # the controller runs until it is stopped
        self.executor_kind = self.options["executor"]
        self.runner = ControllerRunner(self.params)
        warm_up("controller")  # compile (or load) the kernel now, before the start handshake: no step pays for it
        self.joints: List[str] = list(self.params["joints"])
        self.n = len(self.joints)
        self.dt = self.params["dt"]  # s
        self.diagnostic_topics = self.options["output.diagnostic_topics"]

        # created by advertise_commands once our /joint_states subscription has matched the simulator's
        # publisher: a lockstep simulator starts when it sees this publisher, and a state it sent before our
        # (volatile) subscription had matched it would be lost for good
        self.command_pub = None
        # our simulator's lockstep: one command in flight, so a deep history only serves a recorder that fell
        # behind; against anything else (realtime, wall-clock stamps) a reader must skip to the newest command
        self.lockstep_commands = one_command_in_flight(self.options["timing.mode"], self.options["timing.time_source"])
        self.command_msg = Float64MultiArray()
        # the answer's step, "step:<k>": a lockstep simulator steps only on the answer to its pending state
        self.command_dim = MultiArrayDimension(label="", size=self.n, stride=self.n)
        # and our session (core.command_gate): the simulator takes commands from this controller only
        self.session_dim = MultiArrayDimension(label=new_session(), size=1, stride=1)
        # read-only, not a setting: the simulator reads it at the start handshake and binds this session before
        # state 0, so a faster second command source cannot be bound instead (core.command_gate.SessionLookup)
        self.declare_parameter(SESSION_PARAMETER, self.session_dim.label, ParameterDescriptor(
            description="the session label this controller sends with every command (layout.dim[1].label); "
                        "drawn at start, read by the simulator at the start handshake", read_only=True),
            ignore_override=True)  # a params file's value (a `ros2 param dump`) is not this run's session
        self.command_msg.layout.dim = [self.command_dim, self.session_dim]
        self.answered: Optional[Tuple[int, List[float], List[float]]] = None  # (k, q, dq) of the last command sent
        self.repeated_states = 0        # re-sent states answered again
        self.outputs = {name: StampedJointState(self.create_publisher(JointState, topics.relative(name), RECORDED),
                                                  self.joints)
                        for name in (topics.REFERENCE, topics.BOUNDS_LOWER, topics.BOUNDS_UPPER, topics.ERROR,
                                     topics.GAINS, topics.NETWORK, topics.TORQUE)}
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.relative(topics.DIAGNOSTICS), PUBLISHED)
        check_output_file("output.series", self.options["output.series"])  # fail at start, not at exit
        self.series = SeriesBuffer(CONTROLLER_COLUMNS, self.n) if self.options["output.series"] else None

        self.joint_map = JointMap(self.joints)
        self.mismatch = JointMismatch(self.joints, self.options["joint_mismatch_timeout"])
        self.fatal: Optional[str] = None  # why the node ended itself (one line, printed by run_node)
        self.name_report = NameReport()  # joint orders already mentioned
        self.timeline = StampTimeline(self.options["stamp_rebase_timeout"])
        self.time_base = TimeBase(self.options["timing.time_source"], self.dt, self.options["timing.max_dt"])
        self.stamp_age = StampAge(self.options["timing.max_state_age"])  # > 0 only with time_source stamps
        self.computed = 0
        self.dropped_states = 0
        self.lost_states = 0            # states DDS lost before this node took them (sample-lost events)
        self.non_finite_outputs = 0
        self.breached_steps = 0
        self.command_matched = False
        self.pending_command: Optional[List[float]] = None
        self.pending_outputs = None  # the held first command's diagnostics (publish_outputs arguments)
        self.wall_start: Optional[float] = None
        self.cpu_start = 0.0
        self.last_compute_wall = 0.0
        self.input_faults: Dict[str, int] = dict.fromkeys(INPUT_FAULTS, 0)
        self.log_throttle = LogThrottle()  # warnings on per-step paths: at most one per key and period
        self.watchdog = StateWatchdog(self.options["state_timeout"])
        self.fallback_commands = 0      # commands the watchdog published
        self.new_runs = 0               # time went back to step 0 from a simulator that was new
        self.rebases = 0                # time lines followed after stamp_rebase_timeout
        self.fallback_msg = Float64MultiArray()  # labelled, so a lockstep simulator does not step on it
        self.fallback_msg.layout.dim = [MultiArrayDimension(label="watchdog", size=self.n, stride=self.n),
                                        self.session_dim]
        self.outside_start: Optional[str] = None  # the first state was outside [y_min(0), y_max(0)]
        self.checked_start = False
        self.network_resets = 0

        # Fast DDS's sample-lost events count what never reached this node (issue 12 item 4: a burst into a
        # full queue used to vanish without a counter moving)
        self.state_sub = self.create_subscription(JointState, topics.relative(topics.JOINT_STATES), self.on_state,
                                                  state_qos(self.options["joint_states.reliability"]),
                                                  event_callbacks=SubscriptionEventCallbacks(
                                                      message_lost=self.on_states_lost))
        self.add_on_set_parameters_callback(self.guard.check)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics_timer = self.create_timer(1.0, self.publish_diagnostics, clock=wall)
        self.flush_timer = self.create_timer(0.01, self.flush_pending_command, clock=wall)
        self.advertise_timer = self.create_timer(0.01, self.advertise_commands, clock=wall)
        self.watchdog_timer = self.create_timer(self.watchdog.period, self.check_state_timeout, clock=wall)
        self.simulator_timer = self.create_timer(0.1, self.watch_simulator, clock=wall)
        self.reset_service = self.create_service(Trigger, "~/reset_network", self.on_reset_network)
        self.get_logger().info(
            f"{self.runner.controller.name} for {self.n} joints {self.joints}, dt = {self.dt:g} s, time source "
            f"{self.time_base.source}; "
            f"waiting for {self.shown[topics.JOINT_STATES]}")

    # ------------------------------------------------------------------ input

    def measured_state(self, msg: JointState) -> Tuple[List[float], List[float]]:
        """Our q, dq from a message, by joint name (core.joint_map); remapped or extra joints are counted."""
        q, dq, unknown, reordered = self.joint_map.measure(msg.name, msg.position, msg.velocity)
        if unknown:
            self.input_faults["unknown_joint"] += 1
        if reordered:
            self.input_faults["reordered"] += 1
        if (unknown or reordered) and self.name_report.first_time(msg.name):
            # a normal joint_state_broadcaster message: said once per list of names, quietly (core.joint_map)
            extra = f", ignoring {unknown} (not controlled here)" if unknown else ""
            self.get_logger().info(f"{self.shown[topics.JOINT_STATES]}: joints {list(msg.name)} matched by name to "
                                   f"{self.joints}{extra}")
        return q, dq

    def joint_mismatch(self, names) -> None:
        """A state without our joints: a periodic error, and after joint_mismatch_timeout the end (core.joint_map)."""
        now = time.monotonic()
        expired = self.mismatch.rejected(names, now)
        what = self.mismatch.describe(self.shown[topics.JOINT_STATES], now)
        if expired:
            self.fatal = f"{what}; stopped after joint_mismatch_timeout = {self.mismatch.timeout:g} s"
            self.exit_code = 1
            self.done = True  # the spin loop ends after this callback; run_node prints self.fatal
        elif self.log_throttle.due("joint_mismatch", 1.0):
            after = (f"exiting after joint_mismatch_timeout = {self.mismatch.timeout:g} s" if self.mismatch.timeout
                     else "waiting (joint_mismatch_timeout = 0)")
            self.get_logger().error(f"{what}; no command can be sent; {after}")

    def reject(self, kind: str, text: str) -> None:
        self.dropped_states += 1
        self.input_faults[kind] += 1
        if self.log_throttle.due(kind, 1.0):  # per kind
            self.get_logger().warning(f"{self.shown[topics.JOINT_STATES]}: dropped a state ({kind}): {text} "
                                      f"({self.input_faults[kind]} so far)")

    def on_state(self, msg: JointState) -> None:
        try:
            q, dq = self.measured_state(msg)
        except JointStateRejected as exc:
            if exc.kind == "missing_joint":
                self.joint_mismatch(msg.name)
            self.reject(exc.kind, str(exc))
            return
        self.mismatch.valid()
        stamp = msg.header.stamp
        base = self.time_base
        if self.stamp_age.on:  # timing.max_state_age: a late state is not controlled as current
            stamped = TL.stamp_ns(stamp.sec, stamp.nanosec)
            late = self.stamp_age.problem(stamped, self.get_clock().now().nanoseconds)
            if late:
                self.reject("old_stamp", f"{base.describe(stamped)}: {late}")
                return
        # the key the time line orders states by: the step (steps), the stamp in ns (stamps), the clock (clock)
        k = base.key(stamp.sec, stamp.nanosec,
                     self.get_clock().now().nanoseconds if base.source == TL.CLOCK else 0)
        now = time.monotonic()
        last = self.timeline.last_k
        lasted = self.timeline.stale_lasted(now)  # s of old stamps before this one (for the re-base message)
        # compared only for a stamp that is not new: a re-sent state (the per-step path skips the list compare)
        repeats = last is not None and k <= last and self.answered is not None and self.answered == (k, q, dq)
        decision = self.timeline.decide(k, now, repeats)
        if decision == TL.REPEAT:
            self.answer_again(k)
            return
        if decision == TL.STALE:
            said = base.describe
            this = f"stamp of {said(k)}" if base.source == TL.STEPS else said(k)  # a stamp in steps mode names a step
            self.reject("stale_stamp", f"{this} after {said(last)}" if k < last else
                        f"{this} again, with other values than the state answered (a publisher that stamps "
                        "every state alike, e.g. 0, needs timing.time_source: clock)")
            return
        if decision == TL.NEW_RUN:
            self.new_runs += 1
            self.start_new_run(f"time went back from {base.describe(last)} to 0 after the simulator left; a new run")
        elif decision in (TL.REBASE_NEW_RUN, TL.REBASE):
            self.rebases += 1
            if decision == TL.REBASE_NEW_RUN:  # the stale states began at step 0: a simulator restarted
                self.start_new_run(f"every state for {lasted:.2f} s was older than {base.describe(last)}, from "
                                   f"step 0 on (stamp_rebase_timeout); a new run")
            elif k == last:
                self.get_logger().error(f"{self.shown[topics.JOINT_STATES]}: states of {base.describe(k)} other than the one "
                                        f"answered came for {lasted:.2f} s (a second publisher, or a stray state "
                                        f"took this step?); answering one once, the controller's state kept")
            else:
                self.get_logger().error(f"{self.shown[topics.JOINT_STATES]}: every state for {lasted:.2f} s was older "
                                        f"than {base.describe(last)} (a stray future stamp?); following the states' "
                                        f"time line from {base.describe(k)}, the controller's state kept")
        if self.watchdog.feed(now):
            self.resume_after_outage()
        tick = base.tick(k)  # steps: t = k * dt exactly the simulator's t_k, and dt the nominal period
        if tick.gap:
            self.runner.controller.forget_rates()  # a quotient over the gap means nothing; the weights are kept
            if self.log_throttle.due("gap", 1.0):
                self.get_logger().warning(
                    f"{self.shown[topics.JOINT_STATES]}: {tick.spacing:.6g} s since the previous state (timing.max_dt "
                    f"= {base.max_dt:g} s); difference quotients restarted, this step at the nominal dt "
                    f"({base.gaps} gaps so far)")
        t = tick.t
        ref, bnd, out = self.runner.compute(t, q, dq, tick.dt)
        if not self.checked_start:
            self.checked_start = True
            self.check_start(q, bnd)
        tau_sat = out.tau_sat
        if not all(map(math.isfinite, tau_sat)):
            self.non_finite_outputs += 1
            if self.log_throttle.due("non_finite_output", 1.0):
                self.get_logger().error(f"the controller produced a non-finite torque {tau_sat} at t = {t:.6g} s; "
                                        "not published")
            return
        label = k if base.source == TL.STEPS else step_of_stamp(stamp.sec, stamp.nanosec, self.dt)
        self.command_dim.label = f"step:{label}"
        self.publish_command(tau_sat)
        self.answered = (k, q, dq)
        if msg.header.frame_id == topics.END_OF_RUN:  # the simulator's final state: it is leaving
            self.watchdog.run_ended()
            self.timeline.simulator_left = True
        self.last_compute_wall = time.monotonic()
        if self.wall_start is None:
            self.wall_start = time.monotonic()
            self.cpu_start = time.process_time()
        self.computed += 1
        d = out.diag
        if d.breached:
            self.breached_steps += 1
            if self.log_throttle.due("breach", 1.0):
                self.get_logger().warning(f"barrier breached at t = {t:.6g} s (some |zeta| >= 1, zeta = {d.zeta}); "
                                          f"{self.breached_steps} steps so far")
        if self.diagnostic_topics:
            if self.command_matched:
                self.publish_outputs(stamp.sec, stamp.nanosec, d, ref, bnd, tau_sat)
            else:  # the first command is held until every output is matched: hold its diagnostics too
                self.pending_outputs = (stamp.sec, stamp.nanosec, d, ref, bnd, tau_sat)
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

    def start_new_run(self, why: str) -> None:
        """Time starts again at step 0: reset the controller's state (network weights included)."""
        if self.log_throttle.due("new_run", 1.0):
            self.get_logger().warning(f"{self.shown[topics.JOINT_STATES]}: {why}: resetting the controller's state")
        self.runner.controller.reset()
        self.time_base.new_run()
        self.reset_run_counters()
        self.checked_start = False
        self.command_matched = False  # a new simulator: hold the first command until it is matched
        self.flush_timer.reset()

    def on_states_lost(self, status) -> None:
        self.lost_states += status.total_count_change

    def reset_run_counters(self) -> None:
        """A new run: its counters start at 0 (commands, drops, breaches, ...: the summary and /diagnostics
        describe this run); what describes the node (new runs, re-bases, network resets, watchdog outages) is kept."""
        self.computed = 0
        self.dropped_states = 0
        self.lost_states = 0
        self.non_finite_outputs = 0
        self.breached_steps = 0
        self.repeated_states = 0
        self.input_faults = dict.fromkeys(INPUT_FAULTS, 0)
        self.stamp_age.new_run()
        self.outside_start = None
        self.wall_start = None
        self.last_compute_wall = 0.0

    def watch_simulator(self) -> None:
        """Wall timer: note when no simulator is there (no state publisher, or no command subscriber).

        Only after that is a state of step 0 a new run at once; from a simulator
        still there, it is a stray stamp and is dropped.
        """
        listeners = self.options["timing.listeners"]
        subscriptions = self.command_pub.get_subscription_count() if self.command_pub is not None else 1 + listeners
        if not WD.simulator_present(self.state_sub.get_publisher_count(), subscriptions, listeners):
            self.timeline.simulator_left = True

    def answer_again(self, k: int) -> None:
        """The simulator re-sent the state we answered last: send the same command again (no new step)."""
        self.repeated_states += 1
        if self.watchdog.feed(time.monotonic()):
            self.resume_after_outage()
        if self.log_throttle.due("repeated_state", 1.0):
            self.get_logger().warning(f"{self.shown[topics.JOINT_STATES]}: state of {self.time_base.describe(k)} came "
                                      "again (the simulator did not get our command, or the publisher stamps every state alike: "
                                      "timing.time_source: clock for one that does not stamp); sending it again "
                                      f"({self.repeated_states} so far)")
        if self.command_matched:  # else the first command is still pending and goes out once matched
            self.command_pub.publish(self.command_msg)

    # ------------------------------------------------------------------ output

    def advertise_commands(self) -> None:
        """Create the command publisher once /joint_states has a matched publisher (the start handshake)."""
        if self.command_pub is None and self.state_sub.get_publisher_count() > 0:
            self.command_pub = self.create_publisher(Float64MultiArray, topics.relative(topics.COMMANDS),
                                                     loop_topic_qos(self.lockstep_commands))
        if self.command_pub is not None:
            self.advertise_timer.cancel()

    def publish_command(self, tau_sat: List[float]) -> None:
        """Publish the command, or keep it until the simulator's subscription is matched.

        Until the command publisher has matched a subscription, a reliable
        message would be lost; the first command is held and sent by
        :meth:`flush_pending_command` as soon as the match appears.
        """
        self.command_msg.data = tau_sat
        if self.command_pub is None:  # a state came in before the advertise timer ran: we are matched
            self.advertise_commands()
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
        if self.command_pub is None or self.command_pub.get_subscription_count() < 1 + listeners:
            return False
        return not listeners or all(o.publisher.get_subscription_count() >= listeners
                                    for o in self.outputs.values())

    def publish_outputs(self, sec: int, nanosec: int, d, ref, bnd, tau_sat: List[float]) -> None:
        """The step's diagnostics on the controller's stamped JointState topics (docs/ros.md)."""
        o = self.outputs
        o[topics.TORQUE].publish(sec, nanosec, position=d.tau, effort=tau_sat)
        o[topics.REFERENCE].publish(sec, nanosec, ref.x_d, ref.dx_d, ref.ddx_d)
        o[topics.ERROR].publish(sec, nanosec, d.e1, d.de1, d.e2)
        o[topics.GAINS].publish(sec, nanosec, d.dk1, d.dk2, d.zeta)
        o[topics.NETWORK].publish(sec, nanosec, effort=d.f_hat)
        o[topics.BOUNDS_LOWER].publish(sec, nanosec, bnd.y_min, bnd.dy_min)
        o[topics.BOUNDS_UPPER].publish(sec, nanosec, bnd.y_max, bnd.dy_max)

    def flush_pending_command(self) -> None:
        if self.command_matched:
            self.flush_timer.cancel()
            return
        if self.pending_command is not None and self.outputs_matched():
            self.command_matched = True
            self.flush_timer.cancel()
            if self.pending_outputs is not None:
                if self.diagnostic_topics:  # it may have been switched off meanwhile
                    self.publish_outputs(*self.pending_outputs)
                self.pending_outputs = None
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
            "last_step": str(self.timeline.last_k if self.timeline.last_k is not None else -1),
            "steps_per_second": f"{self.computed / wall:.1f}" if wall > 0 else "0",
            "dropped_states": str(self.dropped_states),
            "lost_states": str(self.lost_states),
            "repeated_states": str(self.repeated_states),
            "new_runs": str(self.new_runs),
            "stamp_rebases": str(self.rebases),
            "non_finite_outputs": str(self.non_finite_outputs),
            "barrier_breached_steps": str(self.breached_steps),
            "cpu_us_per_command": f"{1e6 * cpu / self.computed:.1f}" if self.computed else "0",
        }

    def weights_norm(self) -> float:
        weights = getattr(self.runner.controller, "weights", None)
        return math.sqrt(sum(w * w for row in weights for w in row)) if weights else 0.0

    def safety_statuses(self) -> List[DiagnosticStatus]:
        """The input, watchdog and barrier statuses (one DiagnosticStatus each)."""
        def status(what, level, message, values):
            return DiagnosticStatus(level=level, name=f"{self.label}: {what}", message=message, hardware_id=self.label,
                                    values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        faults = self.input_faults
        bad = sum(faults[k] for k in INPUT_FAULTS if k not in ("reordered", "unknown_joint"))
        lost = self.lost_states
        inp = status("input", DiagnosticStatus.WARN if bad or lost else DiagnosticStatus.OK,
                     ", ".join([f"{bad} states dropped"] * bool(bad) + [f"{lost} states lost (DDS)"] * bool(lost))
                     or "ok",
                     {**faults, "repeated_states": self.repeated_states, "lost_states": lost})  # re-sent and answered again: no fault
        wdog = self.watchdog
        if wdog.timed_out:
            silent = wdog.silent_for(time.monotonic())
            wd = status("watchdog", DiagnosticStatus.ERROR,
                        f"no valid {self.shown[topics.JOINT_STATES]} for {silent:.2f} s; publishing "
                        f"{self.options['state_timeout_action']} torque", {})
        else:
            wd = status("watchdog", DiagnosticStatus.OK, "ok" if wdog.timeout > 0 else "disabled", {})
        wd.values = [KeyValue(key=k, value=str(v)) for k, v in {
            "state_timeout": wdog.timeout, "action": self.options["state_timeout_action"],
            "timed_out": str(wdog.timed_out).lower(), "timeouts": wdog.timeouts,
            "fallback_commands": self.fallback_commands, "network_resets": self.network_resets,
            "weights_norm": repr(self.weights_norm())}.items()]
        if self.outside_start:
            level, message = DiagnosticStatus.ERROR, self.outside_start
        elif self.breached_steps:
            level, message = DiagnosticStatus.WARN, f"barrier breached (|zeta| >= 1) at {self.breached_steps} steps"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        bar = status("barrier", level, message, {"breached_steps": self.breached_steps,
                                                 "start_outside_bounds": str(bool(self.outside_start)).lower()})
        base = self.time_base
        timing = status("timing", DiagnosticStatus.WARN if base.gaps else DiagnosticStatus.OK,
                        f"{base.gaps} gaps longer than timing.max_dt = {base.max_dt:g} s (longest "
                        f"{base.longest_gap:.6g} s)" if base.gaps else "ok",
                        {**base.status(), **self.stamp_age.status()})
        return [inp, wd, bar, timing]

    def publish_diagnostics(self) -> None:
        level, message = DiagnosticStatus.OK, "running" if self.computed else "waiting for joint states"
        if self.breached_steps:
            level, message = DiagnosticStatus.WARN, f"barrier breached (|zeta| >= 1) at {self.breached_steps} steps"
        if self.dropped_states or self.non_finite_outputs:
            level = DiagnosticStatus.WARN
            message = f"{self.dropped_states} states dropped, {self.non_finite_outputs} non-finite torques withheld"
        if self.watchdog.timed_out or self.outside_start:
            level = DiagnosticStatus.ERROR
            message = self.outside_start or f"no valid {self.shown[topics.JOINT_STATES]}: state watchdog active"
        status = DiagnosticStatus(level=level, name=f"{self.label}: control", message=message, hardware_id=self.label,
                                  values=[KeyValue(key=k, value=v) for k, v in self.status().items()])
        msg = DiagnosticArray(status=[status] + self.safety_statuses())
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)

    # ------------------------------------------------------------------ safety

    def check_start(self, q: Sequence[float], bnd) -> None:
        """The first state must lie strictly inside [y_min(0), y_max(0)] (the BLF is undefined outside)."""
        outside = [f"{self.joints[i]} q = {qi:.6g} rad, bounds ({bnd.y_min[i]:.6g}, {bnd.y_max[i]:.6g}) rad"
                   for i, qi in enumerate(q) if not bnd.y_min[i] < qi < bnd.y_max[i]]
        if outside:  # every joint that is out, not the first only
            self.outside_start = (f"the first state is outside the bounds: {'; '.join(outside)}; the barrier is "
                                  "undefined there, the torque stays saturated")
            self.get_logger().error(self.outside_start)
            self.publish_diagnostics()

    def fallback_torque(self) -> List[float]:
        if self.options["state_timeout_action"] == "hold" and len(self.command_msg.data) == self.n:
            return [float(v) for v in self.command_msg.data]
        drive = self.runner.controller.drive
        return [min(max(0.0, lo), hi) for lo, hi in zip(drive.tau_min, drive.tau_max)]

    def command_consumer_present(self) -> bool:
        """Anything besides the listeners takes our commands (core.watchdog.command_consumer_present): judged by
        the command topic alone, since a robot whose state publisher died still applies our last command."""
        return self.command_pub is not None and WD.command_consumer_present(
            self.command_pub.get_subscription_count(), self.options["timing.listeners"])

    def check_state_timeout(self) -> None:
        """Wall timer: no valid state for state_timeout s after the first one -> the fallback torque (core.watchdog)."""
        wdog = self.watchdog
        present = self.command_consumer_present()
        was_out = wdog.timed_out
        action = wdog.check(time.monotonic(), present)
        if action == WD.IDLE:
            # the simulator left (a run ended): stay quiet, so a new simulator's first state gets the first command
            if was_out:
                self.get_logger().info("the command subscriber left; state watchdog idle until the next state")
            return
        if action == WD.QUIET:
            return
        if action == WD.START:
            self.get_logger().warning(
                f"no valid {self.shown[topics.JOINT_STATES]} for {wdog.silent_for(time.monotonic()):.2f} s (state_timeout = "
                f"{wdog.timeout:g} s); publishing {self.options['state_timeout_action']} torque "
                f"{self.fallback_torque()} on {self.shown[topics.COMMANDS]} every {wdog.period:g} s")
            self.publish_diagnostics()
        self.publish_fallback()

    def publish_fallback(self) -> None:
        """The fallback torque (``state_timeout_action``) on the command topic, labelled ``watchdog``."""
        self.fallback_msg.data = self.fallback_torque()
        self.command_pub.publish(self.fallback_msg)
        self.fallback_commands += 1

    def resume_after_outage(self) -> None:
        """States are back after the watchdog acted.  The adaptive state is not touched here: whether the
        difference quotients restart is the control-time spacing's call (TimeBase: a gap beyond timing.max_dt),
        so a lockstep simulator that was paused resumes with the next step and an unchanged computation."""
        self.get_logger().info(f"{self.shown[topics.JOINT_STATES]} back at {self.time_base.describe(self.timeline.last_k)}; "
                               "control resumed")

    def on_reset_network(self, request, response):
        reset = getattr(self.runner.controller, "reset_network", None)
        if reset is None:
            response.success = False
            response.message = f"{self.runner.controller.name} has no network"
            return response
        before = self.weights_norm()
        reset()
        self.network_resets += 1
        response.success = True
        response.message = (f"network weights reset to network.initial_weight (norm {before:.6g} -> "
                            f"{self.weights_norm():.6g})")
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ parameters

    def on_parameters_set(self, parameters) -> None:
        """Post-set: rebuild the controller from the accepted values, keeping its adaptive state."""
        changes, extras = self.guard.accepted(parameters)
        if "state_timeout" in extras:
            self.watchdog.timeout = extras["state_timeout"]
            self.options["state_timeout"] = self.watchdog.timeout
            self.watchdog_timer.cancel()
            self.watchdog_timer = self.create_timer(self.watchdog.period, self.check_state_timeout,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        for name in ("state_timeout_action", "stamp_rebase_timeout"):  # read from options where used
            if name in extras:
                self.options[name] = extras[name]
        self.timeline.rebase_timeout = self.options["stamp_rebase_timeout"]
        if "joint_mismatch_timeout" in extras:
            self.mismatch.timeout = self.options["joint_mismatch_timeout"] = extras["joint_mismatch_timeout"]
        if "output.diagnostic_topics" in extras:
            self.diagnostic_topics = extras["output.diagnostic_topics"]
            self.options["output.diagnostic_topics"] = self.diagnostic_topics
        if not changes:
            return
        self.params = dict(self.guard.values)
        self.runner, carried = retuned_runner(self.runner, self.params)
        self.get_logger().info(f"parameters applied after {self.time_base.describe(self.timeline.last_k)}: "
                               + ", ".join(f"{k} = {v}" for k, v in changes.items())
                               + ("" if carried else "; the controller's adaptive state was reset"))

    # ------------------------------------------------------------------ end

    def publish_exit_fallback(self) -> bool:
        """At exit in the middle of a run: the watchdog's fallback torque (``state_timeout_action``), once, and
        waited for (at most 1 s), so that nothing applies our last live torque after we are gone (a
        ros2_control forward-command effort controller holds its last command).  Not after the simulator's
        end of run, not when only listeners take the commands, not when the watchdog has sent it already."""
        wdog = self.watchdog
        if (not self.command_matched or wdog.last_state is None or wdog.awaiting_new_run or wdog.timed_out
                or not self.command_consumer_present()):
            return False
        self.publish_fallback()
        wait_for_acks([self.command_pub], 1.0)
        self.get_logger().info(f"exiting mid-run: published {self.options['state_timeout_action']} torque "
                               f"{list(self.fallback_msg.data)} on {self.shown[topics.COMMANDS]} once")
        return True

    def close(self) -> str:
        """Called once before destroy_node: the exit fallback, the series file; returns the line to log."""
        self.publish_exit_fallback()
        s = self.status()
        # the run's tail reaches a recorder only if we wait for its acknowledgements (runtime.wait_for_acks);
        # only when listeners were asked for (bringup --record): the acks come with the writer's heartbeat, 3 s
        # after the last sample, though by the time the simulator has left it has usually come already
        if self.options["timing.listeners"]:
            wait_for_acks([o.publisher for o in self.outputs.values()]
                          + ([self.command_pub] if self.command_pub is not None else []))
        path = self.options["output.series"]
        if path and self.series is not None:
            self.series.save(path, {"node": NODE_NAME, "joints": self.joints, "dt": self.dt,
                                    "controller": self.runner.controller.name, "computed": self.computed})
            self.series = None
        return (f"stopped: {s['computed']} commands ({s['steps_per_second']} /s, {s['cpu_us_per_command']} us CPU "
                f"each), {s['dropped_states']} states "
                f"dropped, {s['non_finite_outputs']} non-finite torques withheld, barrier breached at "
                f"{s['barrier_breached_steps']} steps, {s['lost_states']} states lost before they were taken (DDS)")


def main(args=None) -> int:
    return run_node(ControllerNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
