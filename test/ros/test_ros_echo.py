"""blfanbg echo prints messages as ros2 topic echo does."""

from __future__ import annotations

import yaml
from sensor_msgs.msg import JointState

from ros_probe import Probe, wait_exit

from blfanbg_ros.cli.echo import message_to_yaml


def without_dds_noise(out: str) -> str:
    """Fast DDS writes its own transport errors to stdout (e.g. a shared-memory port file another
    process holds); they are not part of the echo."""
    return "".join(line for line in out.splitlines(keepends=True) if "RTPS_" not in line)


def expected_yaml():
    return (
        "header:\n  stamp:\n    sec: 3\n    nanosec: 500\n  frame_id: base\n"
        "name:\n- joint1\n- joint2\n"
        "position:\n- 0.5\n- -1.0e-05\n"
        "velocity:\n- 1.0\n- 2.0\n"
        "effort: []\n"
    )


def sample():
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 500, "base"
    m.name = ["joint1", "joint2"]
    m.position = [0.5, -1e-05]
    m.velocity = [1.0, 2.0]
    return m


def test_yaml_layout_matches_ros2_topic_echo():
    assert message_to_yaml(sample()) == expected_yaml()


def test_truncation_and_no_arr():
    m = sample()
    m.position = [float(i) for i in range(5)]
    text = message_to_yaml(m, truncate_length=2)
    assert "position:\n- 0.0\n- 1.0\n- '...'\n" in text
    assert "position: '<sequence type: double, length: 5>'" in message_to_yaml(m, no_arr=True)


def test_echo_once_prints_a_joint_state(ros_env):
    with Probe("echo_source") as probe:
        pub = probe.node.create_publisher(JointState, "/joint_states", 10)
        msg = sample()
        probe.node.create_timer(0.05, lambda: pub.publish(msg))
        proc = ros_env.python("blfanbg_ros.cli.main", "echo", "/joint_states", "--once")
        probe.spin_until(lambda: proc.poll() is not None, timeout=60)
        rc, out, err = wait_exit(proc, timeout=10)
    assert rc == 0, err
    out = without_dds_noise(out)
    assert out == expected_yaml() + "---\n"
    doc = yaml.safe_load(out.split("---")[0])
    assert list(doc) == ["header", "name", "position", "velocity", "effort"]


def test_echo_count_with_explicit_type(ros_env):
    with Probe("echo_source") as probe:
        from std_msgs.msg import Float64MultiArray
        pub = probe.node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        probe.node.create_timer(0.05, lambda: pub.publish(Float64MultiArray(data=[1.5, -2.0])))
        proc = ros_env.python("blfanbg_ros.cli.main", "echo", "/effort_controller/commands", "--count", "2",
                              "--type", "std_msgs/msg/Float64MultiArray")
        probe.spin_until(lambda: proc.poll() is not None, timeout=60)
        rc, out, err = wait_exit(proc, timeout=10)
    assert rc == 0, err
    one = "layout:\n  dim: []\n  data_offset: 0\ndata:\n- 1.5\n- -2.0\n---\n"
    assert without_dds_noise(out) == one * 2


def test_echo_unknown_topic_fails(ros_env):
    proc = ros_env.python("blfanbg_ros.cli.main", "echo", "/nothing_here", "--wait", "0.5")
    rc, out, err = wait_exit(proc, timeout=30)
    assert rc == 2
    assert "/nothing_here" in err
