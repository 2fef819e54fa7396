"""Namespaces (issue 12, item 9): relative topic names, so two arms share one ROS domain.

Every node process here runs over real DDS on the test's own domain; the
namespaces are set the ROS way, ``--ros-args -r __ns:=/arm1``.
"""

from __future__ import annotations

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

import pytest

from conftest import config
from ros_probe import Probe, ros_args, stop, wait_exit

from blfanbg_ros.core import topics
from blfanbg_ros.core.run_series import load_series
from blfanbg_ros.core.simulation import load_scenario, simulate
from blfanbg_ros.ros.runtime import namespaced_params_args

pytestmark = pytest.mark.serial  # two arms at once: run alone (conftest, make test)

DURATION = 0.2  # s of sim time: 2000 steps at dt = 1e-4 s


def in_namespace(ns, args):
    """``ros_args(...)`` with ``-r __ns:=NS`` (before the params file, as ros2 launch writes it)."""
    return [args[0], "-r", f"__ns:={ns}", *args[1:]]


def test_two_namespaced_pairs_on_one_domain_run_side_by_side(ros_env, tmp_path):
    """Two sim + controller pairs in /arm1 and /arm2 on ONE domain, all four nodes up together: each
    run equals its own offline run (two scenarios with the same joint names, so any crossed message
    would show), and each controller saw only its own simulator's states.

    Both simulators wait for one listener on their topics (``timing.listeners``: the probe here), and the
    probe subscribes only once all four nodes are up, so the runs usually overlap; but that is scheduling,
    not something the test can make true (on CI's 2 cores the second pair once started 1.5 s after the first,
    which had already finished), so it is not asserted. Isolation does not depend on it: both controllers
    are subscribed from before either run to after both, so a state crossing namespaces at any time would
    reach the other controller (its dropped count) and the other run (its offline equality)."""
    runs = {"/arm1": "step.yaml", "/arm2": "periodic.yaml"}
    procs = {}
    with Probe() as probe:
        for ns, name in runs.items():
            cfg = config(name)
            tag = ns.strip("/")
            sim_file, ctrl_file = str(tmp_path / f"{tag}_sim.npz"), str(tmp_path / f"{tag}_ctrl.npz")
            controller = ros_env.python("blfanbg_ros.ros.controller_node",
                                        *in_namespace(ns, ros_args(cfg, output__series=ctrl_file)))
            sim = ros_env.python("blfanbg_ros.ros.sim_node",
                                 *in_namespace(ns, ros_args(cfg, timing__duration=DURATION, output__series=sim_file,
                                                            timing__listeners=1)))
            procs[ns] = (sim, controller, sim_file, ctrl_file)
        everyone = [p for s, c, *_ in procs.values() for p in (s, c)]
        for ns in runs:  # each pair on its own topics, both sides there
            for name, count in ((topics.JOINT_STATES, probe.node.count_publishers),
                                (topics.COMMANDS, probe.node.count_subscribers),
                                (topics.ERROR, probe.node.count_publishers)):
                full = topics.resolve(name, ns)
                assert probe.spin_until(lambda: count(full) == 1, 90, everyone), f"{full}: not there"
        assert probe.node.count_publishers(topics.JOINT_STATES) == 0  # nothing left on the root's names
        assert probe.node.count_subscribers(topics.JOINT_STATES) == 0
        states = {ns: probe.collect(JointState, topics.resolve(topics.JOINT_STATES, ns)) for ns in runs}
        for ns in runs:
            probe.collect(JointState, topics.resolve(topics.DISTURBANCE, ns))
        probe.collect(Clock, topics.CLOCK)  # global: both simulators publish on it
        logs = {}
        for ns, (sim, *_rest) in procs.items():
            rc, _, err = wait_exit(sim, timeout=180)
            assert rc == 0, err
            logs[ns] = err
        probe.spin_until(lambda: False, 0.5)
    for ns, (sim, controller, sim_file, ctrl_file) in procs.items():
        rc, _, cerr = stop(controller)
        assert rc == 0, cerr
        assert "0 states dropped" in cerr, cerr  # no state of the other arm ever reached this controller
        assert f"waiting for {ns}/joint_states" in cerr
        assert f"{ns}/effort_controller/commands" in logs[ns]  # the simulator's log names its own topics
        # its own controller's session, read from that node's parameter service in its namespace
        assert f"bound the session of {ns}/blfanbg_controller at the start handshake" in logs[ns]
        assert "publishers on" not in logs[ns]  # no second command source on either simulator
        scenario = load_scenario(config(runs[ns]))
        offline = simulate(scenario, duration=DURATION)
        series = load_series(sim_file)
        assert list(series["k"]) == list(range(len(offline.t)))
        np.testing.assert_allclose(series["q"], offline.q, rtol=0, atol=1e-9, err_msg=ns)
        np.testing.assert_allclose(series["dq"], offline.dq, rtol=0, atol=1e-9, err_msg=ns)
        np.testing.assert_allclose(series["tau_s"], offline.tau_sat, rtol=0, atol=1e-9, err_msg=ns)
        assert states[ns], f"the probe got nothing on {ns}/joint_states"
    # the two scenarios differ (each controller tracks its own reference; in 0.2 s both arms are still driven
    # at the +20 N*m limit, so their q are alike), so each equal to its own offline run checks independence
    a, b = (load_series(procs[ns][3])["q_d"] for ns in runs)
    assert np.max(np.abs(a - b)) > 0.1


def test_a_params_file_reaches_a_namespaced_node():
    """rcl keys a params block by the node's full name: ``blfanbg_sim:`` alone would not reach
    ``/arm/blfanbg_sim`` (it would run on defaults); the nodes hand rcl a copy keyed in their namespace."""
    cfg = config("planar3_step.yaml")
    for argv, expect in (([], "/blfanbg_sim"), (["-r", "__ns:=/arm"], "/arm/blfanbg_sim")):
        for rewrite in (False, True):
            args = ["sim_node", "--ros-args", *argv, "--params-file", cfg]
            context = Context()
            rclpy.init(args=namespaced_params_args(args) if rewrite else args, context=context,
                       signal_handler_options=SignalHandlerOptions.NO)
            try:
                node = Node("blfanbg_sim", context=context, automatically_declare_parameters_from_overrides=True,
                            start_parameter_services=False)
                assert node.get_fully_qualified_name() == expect
                # initial.position is in the file's own blfanbg_sim block (what /** holds reaches any namespace)
                found = node.has_parameter("initial.position")
                if found:
                    assert len(node.get_parameter("initial.position").value) == 3
                # the root namespace always had it; a namespace has it only with the rewrite
                assert found == (rewrite or not argv), (argv, rewrite)
                node.destroy_node()
            finally:
                rclpy.try_shutdown(context=context)


def test_bringup_namespace(ros_env, tmp_path):
    """``blfanbg bringup --namespace /arm1`` runs its nodes in /arm1: its metrics equal the offline run's;
    a bad namespace is refused in one line before anything starts."""
    import json

    from blfanbg_ros.core.metrics import run_metrics
    from blfanbg_ros import bag as B
    out_json, bag = tmp_path / "m.json", tmp_path / "bag"
    # --record: a recorder in /arm1 that only /arm1's topics reach; the nodes wait for it (timing.listeners),
    # so what it holds shows where they ran (a graph poll could miss a run this short)
    bringup = ros_env.python("blfanbg_ros.cli.main", "bringup", config("step.yaml"), "--duration", "0.05",
                             "--namespace", "/arm1", "--json", str(out_json), "--record", str(bag))
    with Probe() as probe:  # the nodes never show up in the root namespace
        seen = set()

        def look():
            seen.update(probe.node.get_node_names_and_namespaces())
            return bringup.poll() is not None
        probe.spin_until(look, 180)
    rc, out, err = wait_exit(bringup, timeout=30)
    assert rc == 0, err
    assert not {n for n, ns in seen if ns == "/"} & {"blfanbg_sim", "blfanbg_controller"}, seen
    meta = B.bag_info(str(bag))
    assert meta["custom_data"]["blfanbg.namespace"] == "/arm1"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts["/joint_states"] >= 500 and counts["/effort_controller/commands"] >= 500, counts
    scenario = load_scenario(config("step.yaml"))
    c = scenario.controller
    offline = run_metrics(simulate(scenario, duration=0.05), c["metrics.steady_start"], c["metrics.jitter_window"])
    assert json.loads(out_json.read_text()) == json.loads(json.dumps(offline.as_dict()))
    bad = ros_env.python("blfanbg_ros.cli.main", "bringup", config("step.yaml"), "--namespace", "/arm-1")
    rc, out, err = wait_exit(bad, timeout=60)
    assert rc == 2 and err.strip().endswith("rule: /name[/name...], each name letters, digits and _, not starting "
                                            "with a digit, no trailing /"), err


def test_echo_resolves_a_relative_topic_in_its_namespace(ros_env):
    with Probe() as probe:
        pub = probe.node.create_publisher(JointState, "/arm1/joint_states", 10)
        decoy = probe.node.create_publisher(JointState, "/joint_states", 10)
        echo = ros_env.python("blfanbg_ros.cli.main", "echo", "joint_states", "--namespace", "/arm1", "--once",
                              "--type", "sensor_msgs/msg/JointState")
        msg, other = JointState(), JointState()
        msg.name, other.name = ["in_arm1"], ["at_root"]

        def published():
            pub.publish(msg)
            decoy.publish(other)
            return echo.poll() is not None
        assert probe.spin_until(published, 60), "echo printed nothing"
    rc, out, err = wait_exit(echo, timeout=10)
    assert rc == 0, err
    assert "- in_arm1" in out and "at_root" not in out
