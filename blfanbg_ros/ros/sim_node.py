"""``blfanbg_sim``: the PMSM-driven arm as a ROS 2 node (wraps simulation.PlantRunner, or the MuJoCo plant).

Publishes, for every step k (t_k = k * dt):

* ``/joint_states`` (sensor_msgs/JointState): stamp t_k, q, dq and, as effort,
  the torque tau_s applied over the period that ended at t_k (zeros for k = 0);
  the final state of a run with ``timing.duration`` has ``header.frame_id``
  ``topics.END_OF_RUN``, so the controller knows at once that the run ended;
* ``/blfanbg_sim/disturbance`` (JointState): stamp t_k, effort = f_ext at t_k;
* ``/clock`` (rosgraph_msgs/Clock): t_k, every ``timing.clock_period`` of sim time;
* ``/diagnostics`` once a wall second: mode, step, rate, missed/rejected commands;
* ``robot_description`` (std_msgs/String; reliable, transient local, depth 1: latched), once at start-up:
  the arm's URDF (``urdf.robot_description``: the paper arm's ``urdf/paper_2dof.urdf`` text, or the
  resolved ``arm.urdf``; nothing for ``planar_chain``, which has no URDF), for a viewer.

Subscribes ``/effort_controller/commands`` (std_msgs/Float64MultiArray, one
torque per entry of ``joints``, in that order: the ros2_control forward command
controller's convention).  Messages with a non-finite value are dropped with a
throttled warning; a size mismatch is rejected with an error log; neither is
ever applied.

``timing.mode``:

* ``lockstep`` (default): state k is published, and the plant integrates
  [t_k, t_k+1] only once the command for it has arrived, so a run is
  deterministic and equals ``blfanbg simulate``.  The first state waits until
  the controller's subscription and publisher are matched.
* ``realtime``: a wall timer (``timing.realtime_period``) advances the plant by
  as many steps as sim time is behind wall time (times
  ``timing.real_time_factor``); with dt = 1e-4 s and a 1 ms timer that is a
  batch of 10 steps per tick, because a Python timer cannot fire at 10 kHz.
  The last torque is held between commands; steps that ran without a command
  arriving since the previous step are counted and reported.  With no command
  for ``timing.command_timeout`` s the plant keeps stepping with zero torque.

Commands labelled ``watchdog`` (``layout.dim[0].label``: the controller's
state-watchdog fallback) are applied in realtime mode and ignored in lockstep
mode, where only the answer to the pending state advances the plant.

Lockstep re-send: the controller labels each command with the state it
answers (``step:<k>``).  A labelled answer for another state than the pending
one is ignored (``stale_commands``).  A pending state left unanswered for
``timing.resend_period`` s of wall time is published again
(``resent_states``): a lost state or command then costs that delay, not the
run, and the run stays deterministic, because the controller answers a
repeated state with its earlier command and we step on one answer only.
State 0 is re-sent in any case: a controller that kept its command publisher
from an earlier run can still be matching our new /joint_states publisher when
state 0 goes out, and would never see it.  Later states are re-sent only once
the answers carry labels: an unlabelled command (another controller) cannot be
told from a second answer to a repeat, so such a controller gets no re-send
after state 0, and a warning if it answered after a re-sent state 0.

``timing.duration`` > 0 stops stepping after round(duration / dt) steps; the
node then publishes the final state, logs a summary and exits with status 0.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Dict, List, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from blfanbg_ros.core import topics
from blfanbg_ros.core.plant import plant_from_params
from blfanbg_ros.ros.params import ParameterGuard, declare_schema_parameters
from blfanbg_ros.ros.runtime import (INPUT, LATCHED, PUBLISHED, RECORDED, loop_topic_qos, LogThrottle, StampedJointState, contract_names,
                                     node_label, run_node, stamp_of_step, wait_for_acks)
from blfanbg_ros.core.run_series import SIM_COLUMNS, SeriesBuffer
from blfanbg_ros.core.sensor import SensorStage, sensor_from_params
from blfanbg_ros.core.schema import ParameterError, check_output_file
from blfanbg_ros.core.urdf import robot_description
from blfanbg_ros.core.command_gate import (FOREIGN, SESSION_PARAMETER, CommandGate, SessionLookup, handshake_refusal,
                                           node_text, session_of)
from blfanbg_ros.core.pacing import CommandTimeout, DeadlineMonitor, LoopLatency, RealtimePacer
from blfanbg_ros.core.warmup import warm_up
from blfanbg_ros.plants import plant_runner

NODE_NAME = "blfanbg_sim"
LISTENER_SETTLE_S = 0.5  # s (wall), with timing.listeners > 0: discovery time before state 0


class SimNode(Node):
    """The simulator: one PlantRunner, stepped in lockstep with the controller or on a wall timer."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.shown = contract_names(self)  # full topic names (namespace, remaps) for log lines
        self.label = node_label(self)      # the node on /diagnostics (global): arm/blfanbg_sim in /arm
        try:
            self.params, self.options = declare_schema_parameters(self, "sim")
        except ParameterError:
            self.destroy_node()
            raise
        self.guard = ParameterGuard("sim", self.params)
        self.exit_code = 0
        self.done = False
        self.executor_kind = self.options["executor"]
        if self.options["timing.mode"] == "lockstep" and self.options["timing.stamps"] == "wall":
            self.destroy_node()
            raise ParameterError("timing.stamps: wall, rule: needs timing.mode realtime (lockstep labels its states "
                                 "and answers with the sim-time step k)")
        self.runner = plant_runner(self.params)  # plant.backend: builtin, or mujoco (a one-line error without it)
        warm_up("plant")  # compile (or load) the kernel now, before the start handshake: no step pays for it
        self.joints: List[str] = list(self.params["joints"])
        self.n = len(self.joints)
        self.dt = self.params["dt"]  # s
        # sensor.*: what /joint_states carries is the measured state (the true one with the sensor off), made
        # once per step k, as the offline loop measures it
        self.sensor = SensorStage(sensor_from_params(self.params), self.n, self.dt)
        self.measured = self.sensor.measured_lists(self.runner.k, self.runner.state)
        self.lockstep = self.options["timing.mode"] == "lockstep"
        duration = self.options["timing.duration"]  # s
        self.total_steps: Optional[int] = int(round(duration / self.dt)) if duration > 0.0 else None
        if self.total_steps == 0:
            self.destroy_node()
            raise ParameterError(f"timing.duration: {duration} s is shorter than one period dt = {self.dt} s, "
                                 "rule: 0 or >= dt")
        self.stamp_base = 0  # steps: wall stamps are those of step stamp_base + k (set at the start)
        self.latency = LoopLatency()  # realtime: the wall-clock round trip, state out to its command back
        clock_period = self.options["timing.clock_period"]
        self.clock_every = max(1, int(round(clock_period / self.dt))) if clock_period > 0.0 else 1
        progress = self.options["timing.progress_period"]
        self.progress_every = max(1, int(round(progress / self.dt))) if progress > 0.0 else 0
        self.commands = CommandTimeout(self.options["timing.command_timeout"])  # realtime: zero torque after it
        self.zero_torque = [0.0] * len(self.params["joints"])
        self.watchdog_commands = 0      # lockstep: controller watchdog fallbacks ignored
        self.resend_period = self.options["timing.resend_period"]  # s (wall), 0 = off
        self.pending_label = "step:0"   # lockstep: the label of the answer to the pending state
        self.pending_since = 0.0        # monotonic s at which the pending state was (last) published
        self.labelled_answers = False   # the controller labels its commands: re-sending is safe
        self.warned_unlabelled = False
        self.resent_states = 0
        self.stale_commands = 0         # lockstep: labelled answers to a state no longer pending
        self.gate = CommandGate()       # the controller's session, bound at the start handshake
        self.session_lookup = SessionLookup()  # ... read from the handshake peer's command_session parameter
        self.session_client = None
        self.session_future = None
        self.handshake_refused: Optional[str] = None  # the last reason logged for not starting
        self.fatal: Optional[str] = None  # why the node ended itself (one line, printed by run_node)
        # realtime: late and missed commands, lags, and timing.max_lag (core.pacing.DeadlineMonitor)
        self.deadlines = DeadlineMonitor(self.dt, self.options["timing.max_lag"],
                                         self.options["timing.realtime_period"] * self.options["timing.real_time_factor"])

        # outputs
        loop_qos = loop_topic_qos(self.lockstep)   # runtime: deep in lockstep, shallow in realtime
        self.state_out = StampedJointState(self.create_publisher(JointState, topics.relative(topics.JOINT_STATES), loop_qos),
                                           self.joints)
        self.disturbance_out = StampedJointState(self.create_publisher(JointState, topics.relative(topics.DISTURBANCE), RECORDED),
                                                 self.joints)
        self.clock_pub = self.create_publisher(ClockMsg, topics.relative(topics.CLOCK), loop_qos)
        self.clock_msg = ClockMsg()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, topics.relative(topics.DIAGNOSTICS), PUBLISHED)
        urdf_text = robot_description(self.params)
        self.description_pub = None
        if urdf_text is not None:  # latched: a viewer started later still gets it
            self.description_pub = self.create_publisher(String, topics.relative(topics.ROBOT_DESCRIPTION), LATCHED)
            self.description_pub.publish(String(data=urdf_text))
        check_output_file("output.series", self.options["output.series"])  # fail at start, not at exit
        self.series = SeriesBuffer(SIM_COLUMNS, self.n) if self.options["output.series"] else None

        # run state
        self.tau_s: List[float] = [0.0] * self.n        # N*m, applied over the last period
        self.held: List[float] = [0.0] * self.n         # N*m, latest accepted command
        self.started = False
        self.finished = False
        self.rejected_commands = 0
        self.dropped_commands = 0
        self.log_throttle = LogThrottle()  # warnings on per-step paths: at most one per key and period
        self.unexpected_commands = 0                    # a command with no state waiting for it (before the start, ...)
        self.max_lag = 0.0                              # realtime: s, wall time ahead of sim time
        self.wall_start = 0.0
        self.cpu_start = 0.0
        self.commands.last = time.monotonic()
        self.last_timeout_warning = 0.0
        self.warned_publishers = False
        self.listeners_ready_since: Optional[float] = None
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.command_sub = self.create_subscription(Float64MultiArray, topics.relative(topics.COMMANDS), self.on_command, INPUT)
        self.add_on_set_parameters_callback(self.check_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.start_timer = self.create_timer(0.02, self.try_start, clock=self.wall)
        self.watchdog = self.create_timer(min(self.commands.timeout, 0.5) if self.commands.timeout > 0 else 0.5,
                                          self.check_command_timeout,
                                          clock=self.wall)
        self.diagnostics_timer = self.create_timer(1.0, self.publish_diagnostics, clock=self.wall)
        self.resend_timer = (self.create_timer(self.resend_period / 2.0, self.check_resend, clock=self.wall)
                             if self.lockstep and self.resend_period > 0.0 else None)
        self.step_timer = None
        self.listeners = self.options["timing.listeners"]
        self.get_logger().info(
            f"{self.options['timing.mode']} mode, {self.n} joints {self.joints}, dt = {self.dt:g} s, "
            + (f"{self.total_steps} steps ({duration:g} s)" if self.total_steps else "no duration limit")
            + f"; waiting for the controller on {self.shown[topics.JOINT_STATES]} and {self.shown[topics.COMMANDS]}"
            + (f" and {self.listeners} listener(s) on every published topic" if self.listeners else ""))

    # ------------------------------------------------------------------ start

    def try_start(self) -> None:
        """Publish state 0 once the controller is matched both ways (and the listeners, if any)."""
        if self.started:
            return
        if (self.state_out.publisher.get_subscription_count() < 1 + self.listeners
                or self.command_sub.get_publisher_count() < 1):
            self.forget_peer_session()
            return
        endpoints = self.get_publishers_info_by_topic(self.shown[topics.COMMANDS])
        publishers = [(e.node_namespace, e.node_name) for e in endpoints]
        refusal = handshake_refusal(
            publishers,
            [(e.node_namespace, e.node_name) for e in self.get_subscriptions_info_by_topic(self.shown[topics.JOINT_STATES])])
        if refusal is not None:
            self.forget_peer_session()
            if refusal != self.handshake_refused:  # once per reason
                self.handshake_refused = refusal
                self.get_logger().warning(f"not starting: {refusal} ({self.shown[topics.COMMANDS]}, "
                                          f"{self.shown[topics.JOINT_STATES]}); waiting")
            return
        # asked from the first tick the handshake holds, while the listeners settle; the publisher's GID in the
        # key: a controller restarted under the same name is asked again
        session_known = self.peer_session_known(publishers[0], tuple(endpoints[0].endpoint_gid))
        if self.listeners and (self.disturbance_out.publisher.get_subscription_count() < self.listeners
                               or self.clock_pub.get_subscription_count() < self.listeners):
            return
        if self.listeners:
            # Our publishers see the listeners' subscriptions before those have matched every publisher of
            # the run (ours and the controller's), and a volatile subscription drops what comes before its
            # match: give discovery a moment, so a recorder gets the run from its first message.
            now = time.monotonic()
            if self.listeners_ready_since is None:
                self.listeners_ready_since = now
            if now - self.listeners_ready_since < LISTENER_SETTLE_S:
                return
        if not session_known:
            return
        if self.session_lookup.outcome:
            self.gate.bind(self.session_lookup.outcome)
        self.started = True
        self.start_timer.cancel()
        self.get_logger().info("controller matched; starting at t = 0")
        if self.options["timing.stamps"] == "wall":
            self.stamp_base = round(time.time() / self.dt)
        self.wall_start = time.monotonic()
        self.cpu_start = time.process_time()
        self.commands.last = self.wall_start
        if self.lockstep:
            self.publish_state()
        else:
            self.publish_state()
            self.step_timer = self.create_timer(self.options["timing.realtime_period"], self.on_realtime_tick,
                                                clock=self.wall)

    def peer_session_known(self, peer, gid) -> bool:
        """Ask the handshake peer for its ``command_session`` parameter (core.command_gate.SessionLookup); True
        once the lookup has an outcome: a session to bind now, or none (the first accepted command binds it)."""
        lookup, now = self.session_lookup, time.monotonic()
        if lookup.ask((peer, gid), now):  # a new peer: a new client
            self.drop_session_client()
            self.session_client = self.create_client(GetParameters, f"{node_text(peer)}/get_parameters")
        if lookup.outcome is not None:
            return True
        if self.session_future is not None and self.session_future.done():
            response = self.session_future.result()
            value = response.values[0] if response is not None and response.values else None
            lookup.answer(value.string_value if value is not None and value.type == ParameterType.PARAMETER_STRING
                          else None)
        elif self.session_client.service_is_ready() and lookup.request_due(now):
            if self.session_future is not None:  # unanswered: a request sent as the service appeared can be lost
                self.session_client.remove_pending_request(self.session_future)
            self.session_future = self.session_client.call_async(GetParameters.Request(names=[SESSION_PARAMETER]))
            lookup.sent(now)
        if lookup.outcome is None and not lookup.expire(now):
            return False
        if lookup.outcome:
            self.get_logger().info(f"bound the session of {node_text(peer)} at the start handshake "
                                   f"(its {SESSION_PARAMETER} parameter)")
        else:
            self.get_logger().info(f"{node_text(peer)} {lookup.reason}: the first command accepted binds its session "
                                   "(docs/safety.md, Trust model)")
        self.drop_session_client()
        return True

    def forget_peer_session(self) -> None:
        """The handshake no longer holds: a lookup started for it begins again when it holds again."""
        if self.session_lookup.peer is not None:
            self.session_lookup.forget()
            self.drop_session_client()

    def drop_session_client(self) -> None:
        if self.session_client is not None:
            self.destroy_client(self.session_client)
        self.session_client = self.session_future = None

    # ------------------------------------------------------------------ commands

    def on_command(self, msg: Float64MultiArray) -> None:
        data = msg.data
        if len(data) != self.n:
            self.rejected_commands += 1
            if self.log_throttle.due("size_mismatch", 1.0):
                self.get_logger().error(
                    f"{self.shown[topics.COMMANDS]}: rejected a command with {len(data)} values; expected {self.n}, one per "
                    f"joint in the order {self.joints}")
            return
        tau = data.tolist()
        if not all(map(math.isfinite, tau)):
            self.dropped_commands += 1
            if self.log_throttle.due("non_finite", 1.0):
                self.get_logger().warning(f"{self.shown[topics.COMMANDS]}: dropped a command with a non-finite value {tau}")
            return
        dims = msg.layout.dim
        label = dims[0].label if dims else ""
        if self.gate.admit(session_of([d.label for d in dims])) == FOREIGN:
            if self.gate.warn_once():
                self.get_logger().warning(
                    f"{self.shown[topics.COMMANDS]}: ignored a command from another source than the controller of the "
                    f"start handshake (label {label!r}, not its session); every such command is counted as "
                    "foreign_commands on /diagnostics and in the summary")
            return
        if label == "watchdog" and self.lockstep:
            self.watchdog_commands += 1  # not the answer to the pending state
            return
        if self.lockstep and label.startswith("step:"):
            self.labelled_answers = True
            if label != self.pending_label:
                self.stale_commands += 1  # a second answer to a re-sent state, or one from before it
                return
        elif self.lockstep and self.resent_states and not self.labelled_answers and not self.warned_unlabelled:
            self.warned_unlabelled = True
            self.get_logger().warning(f"{self.shown[topics.COMMANDS]}: unlabelled commands after state 0 was re-sent: if the "
                                      "controller answered both copies, the plant took one step too many (label "
                                      "commands 'step:<k>' in layout.dim[0].label, or set timing.resend_period 0)")
        back = self.commands.command(time.monotonic())
        if not self.lockstep:
            if not self.started:
                # before state 0 no command answers anything, and the session is not bound yet: not held
                self.unexpected_commands += 1
                return
            if not self.finished:
                self.gate.bind(session_of([d.label for d in dims]))
                answered = int(label[5:]) - self.stamp_base if label.startswith("step:") and label[5:].isdigit() else None
                self.deadlines.command(self.runner.k, answered)
                self.latency.answered(answered, time.monotonic())
            self.held = tau
            if back:
                self.get_logger().info(f"{self.shown[topics.COMMANDS]}: commands are back at t = {self.runner.t:.6g} s")
            return
        if not self.started or self.finished:
            self.unexpected_commands += 1
            return
        self.gate.bind(session_of([d.label for d in dims]))
        self.advance(tau)
        if self.total_steps is not None and self.runner.k >= self.total_steps:
            self.finish()

    # ------------------------------------------------------------------ stepping

    def advance(self, tau: List[float]) -> None:
        """Integrate one period with tau, then publish the new state first and the rest after it."""
        runner = self.runner
        k = runner.k
        series = self.series
        if series is not None:
            series.k.append(k)
            cols = series.columns
            cols["q"].extend(runner.x[:self.n])
            cols["dq"].extend(runner.x[self.n:])
        tau_s, f_ext = runner.advance(tau)
        self.measured = self.sensor.measured_lists(runner.k, runner.state)
        self.tau_s = tau_s
        self.publish_state()
        sec, nanosec = self.stamp(k)
        self.disturbance_out.publish(sec, nanosec, effort=f_ext)
        if series is not None:
            cols["tau_s"].extend(tau_s)
            cols["f_ext"].extend(f_ext)
        if self.progress_every and runner.k % self.progress_every == 0:
            self.log_progress()

    def stamp(self, k: int):
        """(sec, nanosec) of the state of step k: t_k, or with timing.stamps wall the wall-clock time it is due,
        in whole ns (stamp_base periods, then t_k), so the controller's step label minus stamp_base is k."""
        sec, nanosec = stamp_of_step(k, self.dt)
        if not self.stamp_base:
            return sec, nanosec
        return divmod(self.stamp_base * round(self.dt * 1e9) + sec * 1_000_000_000 + nanosec, 1_000_000_000)

    def publish_state(self) -> None:
        runner = self.runner
        k = runner.k
        sec, nanosec = stamp_of_step(k, self.dt)
        if k % self.clock_every == 0 and self.clock_pub.get_subscription_count():
            stamp = self.clock_msg.clock
            stamp.sec = sec
            stamp.nanosec = nanosec
            self.clock_pub.publish(self.clock_msg)
        if self.total_steps is not None and k >= self.total_steps:  # the final state says so (topics.END_OF_RUN)
            self.state_out.msg.header.frame_id = topics.END_OF_RUN
        if self.stamp_base:
            sec, nanosec = self.stamp(k)
        self.state_out.publish(sec, nanosec, *self.measured, self.tau_s)
        if self.lockstep:
            self.pending_label = f"step:{k}"
            self.pending_since = time.monotonic()
        else:
            self.latency.published(k, time.monotonic())

    def check_resend(self) -> None:
        """Wall timer (lockstep): publish the pending state again if its answer is overdue."""
        if not self.started or self.finished or not (self.labelled_answers or self.runner.k == 0):
            return
        now = time.monotonic()
        if now - self.pending_since < self.resend_period:
            return
        runner = self.runner
        sec, nanosec = stamp_of_step(runner.k, self.dt)
        self.state_out.publish(sec, nanosec, *self.measured, self.tau_s)
        self.pending_since = now
        self.resent_states += 1
        if self.log_throttle.due("resend", 1.0):
            self.get_logger().warning(f"no answer to the state of step {runner.k} for {self.resend_period:g} s "
                                      f"(timing.resend_period); published it again ({self.resent_states} so far)")

    def on_realtime_tick(self) -> None:
        """Run the steps that bring sim time up to (scaled) wall time, holding the last torque."""
        if self.finished:
            return
        pacer = RealtimePacer(self.dt, self.options["timing.real_time_factor"], self.options["timing.max_batch"],
                              self.total_steps)
        wall = time.monotonic() - self.wall_start
        elapsed = pacer.due(wall)  # sim s due
        todo = pacer.steps_due(wall, self.runner.k)
        if self.commands.expires(time.monotonic()):
            self.held = self.zero_torque
            self.get_logger().warning(f"no command on {self.shown[topics.COMMANDS]} for {self.commands.timeout:g} s "
                                      f"(timing.command_timeout); applying zero torque from t = {self.runner.t:.6g} s")
        for _ in range(todo):
            if self.deadlines.step(self.runner.k):  # timing.max_lag: the safe action, then the end
                self.held = self.zero_torque
                self.advance(self.held)
                self.fatal = self.deadlines.tripped + "; applied zero torque and stopped the run"
                self.exit_code = 1
                self.get_logger().error(self.fatal)
                self.finish()
                return
            self.advance(self.held)
        self.max_lag = max(self.max_lag, elapsed - self.runner.t)
        if self.total_steps is not None and self.runner.k >= self.total_steps:
            self.finish()

    # ------------------------------------------------------------------ watchdog, diagnostics

    def check_command_timeout(self) -> None:
        if not self.started or self.finished:
            return
        publishers = self.command_sub.get_publisher_count()
        if self.lockstep and publishers > 1 and not self.warned_publishers:
            self.warned_publishers = True
            self.get_logger().warning(f"{publishers} publishers on {self.shown[topics.COMMANDS]}: lockstep advances one step per "
                                      "command, so every extra command source makes the run wrong")
        now = time.monotonic()
        silent = self.commands.silent_for(now)
        timeout = self.commands.timeout
        if timeout > 0.0 and silent >= timeout and now - self.last_timeout_warning >= timeout:
            self.last_timeout_warning = now
            what = (f"waiting for the command for t = {self.runner.t:.6g} s" if self.lockstep
                    else "applying zero torque")
            self.get_logger().warning(f"no command on {self.shown[topics.COMMANDS]} for {silent:.1f} s; {what}")

    def status(self) -> Dict[str, str]:
        wall = (time.monotonic() - self.wall_start) if self.started else 0.0
        cpu = (time.process_time() - self.cpu_start) if self.started else 0.0  # s, all threads
        steps = self.runner.k
        return {
            "mode": self.options["timing.mode"],
            "step": str(steps),
            "sim_time_s": f"{self.runner.t:.6f}",
            "wall_time_s": f"{wall:.3f}",
            "steps_per_second": f"{steps / wall:.1f}" if wall > 0 else "0",
            "missed_command_steps": str(self.deadlines.missed),
            "rejected_commands": str(self.rejected_commands),
            "dropped_non_finite_commands": str(self.dropped_commands),
            "max_lag_s": f"{self.max_lag:.4f}",
            "command_timeout": str(self.commands.timeout),
            "command_timed_out": str(self.commands.timed_out).lower(),
            "command_timeouts": str(self.commands.timeouts),
            "watchdog_commands_ignored": str(self.watchdog_commands),
            "resent_states": str(self.resent_states),
            "stale_commands_ignored": str(self.stale_commands),
            "foreign_commands": str(self.gate.foreign),
            "unexpected_commands": str(self.unexpected_commands),
            "cpu_us_per_step": f"{1e6 * cpu / steps:.1f}" if steps else "0",
        } | ({} if self.lockstep else self.deadline_status())

    def deadline_status(self) -> Dict[str, str]:
        d = self.deadlines.summary()
        return {"late_commands": str(d["late_commands"]),
                "lag_p50_s": f"{d['lag_p50_s']:.4f}", "lag_p95_s": f"{d['lag_p95_s']:.4f}",
                "lag_p99_s": f"{d['lag_p99_s']:.4f}", "lag_max_s": f"{d['lag_max_s']:.4f}",
                "max_torque_age_s": f"{d['max_torque_age_s']:.4f}", "max_lag": f"{self.deadlines.max_lag:g}",
                "max_lag_tripped": str(d["max_lag_tripped"]).lower()} | {
                    k: (f"{v:.0f}" if isinstance(v, float) else str(v)) for k, v in self.latency.summary().items()}

    def publish_diagnostics(self) -> None:
        values = self.status()
        level = DiagnosticStatus.OK
        message = "running" if self.started else "waiting for the controller"
        missed = self.deadlines.missed
        if missed or self.rejected_commands or self.dropped_commands or self.gate.foreign:
            level = DiagnosticStatus.WARN
            message = (f"{missed} steps without a fresh command, {self.rejected_commands} rejected, "
                       f"{self.dropped_commands} dropped and {self.gate.foreign} foreign commands")
        if self.commands.timed_out:
            level, message = DiagnosticStatus.ERROR, "command watchdog: no command, applying zero torque"
        if self.deadlines.tripped:
            level, message = DiagnosticStatus.ERROR, self.deadlines.tripped
        status = DiagnosticStatus(level=level, name=f"{self.label}: timing", message=message, hardware_id=self.label,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array_msg)

    def log_progress(self) -> None:
        s = self.status()
        extra = "" if self.lockstep else f", {s['missed_command_steps']} steps without a fresh command"
        self.get_logger().info(f"t = {self.runner.t:.3f} s, {s['steps_per_second']} steps/s{extra}")

    def summary(self) -> str:
        s = self.status()
        text = (f"{s['step']} steps, t = {self.runner.t:.6g} s in {s['wall_time_s']} s wall "
                f"({s['steps_per_second']} steps/s), {s['cpu_us_per_step']} us CPU per step, {s['mode']}")
        if not self.lockstep:
            steps = max(1, self.runner.k)
            missed = self.deadlines.missed
            text += (f"; {missed} of {self.runner.k} steps ran without a fresh command "
                     f"({100.0 * missed / steps:.1f} %), sim time lagged wall time by up to "
                     f"{self.max_lag:.4f} s; {s['late_commands']} of {self.deadlines.commands} commands late, "
                     f"command lag p50 {s['lag_p50_s']} s, p95 {s['lag_p95_s']} s, p99 {s['lag_p99_s']} s, "
                     f"max {s['lag_max_s']} s; loop latency p50 {s['latency_p50_us']} us, p99 "
                     f"{s['latency_p99_us']} us, max {s['latency_max_us']} us over {s['latency_answers']} answers; "
                     f"torque age up to {s['max_torque_age_s']} s "
                     f"(timing.max_lag {s['max_lag']} s{', EXCEEDED' if self.deadlines.tripped else ''})")
        if self.gate.foreign:
            text += f"; {self.gate.foreign} foreign commands ignored (not the session of the start handshake)"
        if self.rejected_commands or self.dropped_commands:
            text += f"; {self.rejected_commands} rejected, {self.dropped_commands} non-finite commands dropped"
        if self.resent_states:
            text += (f"; {self.resent_states} states re-sent for want of an answer, {self.stale_commands} "
                     "repeated answers ignored")
        return text

    # ------------------------------------------------------------------ parameters

    def check_parameters(self, parameters):
        """Pre-set: the schema's rules, then what the plant backend can model (MuJoCo has no Table 5 effects)."""
        result = self.guard.check(parameters)
        if result.successful and self.params.get("plant.backend") == "mujoco":
            from blfanbg_ros.plants.mujoco_plant import refuse_table5
            candidate = dict(self.guard.values)
            candidate.update({p.name: p.value for p in parameters if p.name in candidate})
            try:
                refuse_table5(plant_from_params(candidate))
            except ParameterError as exc:
                result.successful, result.reason = False, str(exc)
        return result

    def on_parameters_set(self, parameters) -> None:
        """Post-set: rebuild the plant (state x and k are kept) from the accepted values."""
        changes, extras = self.guard.accepted(parameters)
        self.params = dict(self.guard.values)
        if "timing.command_timeout" in extras:
            self.commands.timeout = extras["timing.command_timeout"]
            self.options["timing.command_timeout"] = self.commands.timeout
            self.watchdog.cancel()
            self.watchdog = self.create_timer(min(self.commands.timeout, 0.5) if self.commands.timeout > 0 else 0.5,
                                              self.check_command_timeout, clock=self.wall)
        if "timing.max_lag" in extras:
            self.deadlines.max_lag = self.options["timing.max_lag"] = extras["timing.max_lag"]
        if changes:
            self.runner.plant = plant_from_params(self.params)
            self.get_logger().info(f"parameters applied at t = {self.runner.t:.6g} s: "
                                   + ", ".join(f"{k} = {v}" for k, v in changes.items()))

    # ------------------------------------------------------------------ end

    def finish(self) -> None:
        """Duration reached: stop stepping and end the spin loop (``close`` then flushes and writes the series)."""
        if self.finished:
            return
        self.finished = True
        if self.step_timer is not None:
            self.step_timer.cancel()
        self.publish_diagnostics()
        self.get_logger().info("finished: " + self.summary())
        self.done = True  # the spin loop ends after this callback

    def leave(self) -> None:
        """After the last step, outside the executor: first stop taking commands, so the controller sees at
        once that the simulator is gone (a recorder alone keeps the topic: the state watchdog must not
        take it for us, core.watchdog.simulator_present), then let the subscribers acknowledge the final
        state (runtime.wait_for_acks: up to 3.5 s in all) and write the series."""
        self.destroy_subscription(self.command_sub)
        # /diagnostics too: its final status (the run's counts, published by finish) must not leave with us
        wait_for_acks((self.state_out.publisher, self.disturbance_out.publisher, self.clock_pub, self.diagnostics_pub))
        self.save_series()

    def save_series(self) -> None:
        path = self.options["output.series"]
        if not path or self.series is None:
            return
        series = self.series
        drive = self.runner.plant.drive
        series.save(path, {"node": NODE_NAME, "joints": self.joints, "dt": self.dt, "mode": self.options["timing.mode"],
                           "tau_min": drive.tau_min.tolist(), "tau_max": drive.tau_max.tolist(),
                           "missed_command_steps": self.deadlines.missed, "steps": self.runner.k,
                           "resent_states": self.resent_states}
                    | ({} if self.lockstep else {"deadlines": self.deadlines.summary(), "latency": self.latency.summary(),
                                                 "stamps": self.options["timing.stamps"]}))
        self.series = None

    def close(self) -> Optional[str]:
        """Called once before destroy_node, however the run ended; returns the line to log."""
        if self.finished:
            self.leave()
            return None  # finish() logged the summary
        self.save_series()
        return ("stopped: " + self.summary()) if self.started else "stopped before the controller was matched"


def main(args=None) -> int:
    return run_node(SimNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
