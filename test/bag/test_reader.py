"""Reading bags: raw and decoded messages, and the run rebuilt from a bag (report)."""

from __future__ import annotations

import json

import numpy as np

from blfanbg_ros import bag as B
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.metrics import run_metrics


def test_rclpy_and_mcap_ros2_decode_the_same_values(run, offline):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    sc, result = run
    d, _ = offline
    k = 1234
    raw = [x for x in B.iter_raw(d, [T.JOINT_STATES, T.COMMANDS, T.TORQUE])]
    by_topic = {}
    for topic, typ, lt, pt, data in raw:
        by_topic.setdefault(topic, []).append((lt, data))
    lt, data = by_topic[T.JOINT_STATES][k]
    m = deserialize_message(data, JointState)
    assert lt == int(round(result.t[k] * 1e9))
    assert list(m.position) == list(result.q[k]) and list(m.velocity) == list(result.dq[k])
    assert list(m.effort) == list(result.tau_sat[k])
    cmd = deserialize_message(by_topic[T.COMMANDS][k][1], Float64MultiArray)
    assert list(cmd.data) == list(result.tau_sat[k])
    tq = deserialize_message(by_topic[T.TORQUE][k][1], JointState)
    assert list(tq.position) == list(result.tau[k]) and len(tq.velocity) == 0
    decoded = B.read_bag(d, [T.TORQUE, T.CLOCK])
    assert len(decoded[T.TORQUE]) == len(result.t)
    assert list(decoded[T.TORQUE][k][1].effort) == list(result.tau_sat[k])
    c = decoded[T.CLOCK][k][1].clock
    assert c.sec * 10**9 + c.nanosec == decoded[T.CLOCK][k][0] == lt


def test_result_from_bag_and_report_equal_the_simulation(run, offline, tmp_path):
    from blfanbg_ros.cli import main as cli
    sc, result = run
    d, _ = offline
    r2 = B.result_from_bag(d)
    for name in ("t", "q", "dq", "q_d", "dq_d", "y_min", "y_max", "tau", "tau_sat", "dk1", "dk2", "zeta", "f_hat",
                 "tau_min", "tau_max"):
        np.testing.assert_array_equal(getattr(r2, name), getattr(result, name), err_msg=name)
    np.testing.assert_allclose(r2.f_true, result.f_true, rtol=0, atol=1e-9)
    assert (r2.scenario, r2.controller, r2.joints, r2.dt) == (result.scenario, result.controller, result.joints,
                                                               result.dt)
    c = sc.controller
    expected = run_metrics(result, c["metrics.steady_start"], c["metrics.jitter_window"]).as_dict()
    out = tmp_path / "report"
    assert cli.main(["report", d, "--out", str(out)]) == 0
    got = json.loads((out / "metrics.json").read_text())
    assert got == json.loads(json.dumps(expected))


def test_read_bag_without_the_test_decoder_says_what_it_needs(offline, monkeypatch):
    import sys
    import pytest
    d, _ = offline
    monkeypatch.setitem(sys.modules, "mcap_ros2.decoder", None)  # as if mcap-ros2-support were not installed
    with pytest.raises(B.BagError, match=r"^read_bag: needs mcap-ros2-support") as info:
        B.read_bag(d)
    assert "\n" not in str(info.value)
