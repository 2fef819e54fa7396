"""CDR: our encoder is exact; rclpy's over-long bytes and the trimmer that fixes them."""

from __future__ import annotations

import pytest

from blfanbg_ros import bag as B


def test_rclpy_serialized_bytes_carry_padding_rosbags_rejects_and_trimming_fixes_it():
    """The known problem: serialize_message's length is Fast CDR's estimate, not the CDR end."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState
    m = JointState()
    m.name = ["joint1", "joint2"]
    m.position = [1.0, 2.0]            # velocity and effort empty, as on the bounds topics
    raw = serialize_message(m)
    exact = B.encode_joint_state(0, m.name, m.position)
    end = B.cdr_end(raw, "sensor_msgs/msg/JointState")
    assert end == len(exact) < len(raw)  # 8 trailing bytes beyond the last sequence length
    store = get_typestore(Stores.ROS2_JAZZY)
    with pytest.raises(SerdeError, match="size mismatch"):
        store.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    trimmed = B.CdrTrimmer("sensor_msgs/msg/JointState")(raw)
    assert len(trimmed) == end
    assert list(store.deserialize_cdr(trimmed, "sensor_msgs/msg/JointState").position) == [1.0, 2.0]
    assert deserialize_message(trimmed, JointState) == m
    # our encoder: zero padding, and the same message rclpy decodes
    assert deserialize_message(exact, JointState) == m
    assert store.deserialize_cdr(exact, "sensor_msgs/msg/JointState").effort.size == 0


def test_trimmer_only_cuts_what_is_beyond_the_end():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    tr = B.CdrTrimmer("sensor_msgs/msg/JointState")
    for pos, vel, eff in [([1.0], [2.0], [3.0]), ([], [], [4.0]), ([], [], []), ([1.0, 2.0], [], [])]:
        m = JointState(name=["a"], position=pos, velocity=vel, effort=eff)
        raw = serialize_message(m)
        for _ in range(2):   # second time from the cache
            out = tr(raw)
            assert out == raw[:len(B.encode_joint_state(0, ["a"], pos, vel, eff))]
    f = serialize_message(Float64MultiArray(data=[1.0, 2.0]))   # already exact (padding bytes are arbitrary)
    assert len(B.CdrTrimmer("std_msgs/msg/Float64MultiArray")(f)) == len(B.encode_float64_multi_array([1.0, 2.0]))
    assert B.CdrTrimmer("diagnostic_msgs/msg/DiagnosticArray")(b"\x00\x01\x00\x00xyz") == b"\x00\x01\x00\x00xyz"
