"""Message definitions: the schemas hold rosbag2's concatenated ros2msg text."""

from __future__ import annotations

from blfanbg_ros import bag as B

from .conftest import mcap_path


def test_schemas_hold_the_concatenated_definitions(offline):
    from mcap.reader import make_reader
    d, _ = offline
    with open(mcap_path(d), "rb") as f:
        schemas = {s.name: s for s in make_reader(f).get_summary().schemas.values()}
    assert set(schemas) == {"sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock", "std_msgs/msg/Float64MultiArray"}
    js = schemas["sensor_msgs/msg/JointState"]
    assert js.encoding == "ros2msg"
    text = js.data.decode()
    sep = "\n" + "=" * 80 + "\n"
    parts = text.split(sep)
    assert parts[0] == B._msg_text("sensor_msgs/msg/JointState")
    assert [p.split("\n", 1)[0] for p in parts[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert parts[1].split("\n", 1)[1] == B._msg_text("std_msgs/msg/Header")
    f64 = schemas["std_msgs/msg/Float64MultiArray"].data.decode()
    assert [p.split("\n", 1)[0] for p in f64.split(sep)[1:]] == ["MSG: std_msgs/MultiArrayLayout",
                                                                  "MSG: std_msgs/MultiArrayDimension"]
