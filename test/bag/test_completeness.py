"""Recording gaps are loud (issue 12 item 4): a bag that lacks steps of its run is found, by topic and step,
and `blfanbg report` (and bringup's check) refuse it with one line per topic."""

from __future__ import annotations

import numpy as np

from blfanbg_ros import bag as B
from blfanbg_ros.bag.completeness import ranges_text, recording_gaps
from blfanbg_ros.core import topics as T


def copy_without(src, dst, drop, custom=None):
    """A copy of bag ``src`` (manifest, custom data updated by ``custom``, every message) without the messages
    ``drop(topic, step)`` names: a recording that missed them."""
    meta = B.read_metadata_yaml(src)
    w = B.BagWriter(dst, manifest=B.read_manifest(src),
                    custom_data={**(meta.get("custom_data") or {}), **(custom or {})})
    channels = {}
    for topic, msgtype, log_time, publish_time, data in B.iter_raw(src):
        if topic not in channels:
            channels[topic] = w.add_topic(topic, msgtype)
        if not drop(topic, int(round(log_time / 1e5))):  # dt = 1e-4 s in config/step.yaml
            w.write(channels[topic], data, log_time, publish_time)
    w.close()
    return dst


def test_a_complete_bag_has_no_gap(offline):
    assert recording_gaps(offline[0]) == []


def test_a_bag_that_lacks_steps_names_each_topic_and_its_steps(offline, tmp_path):
    lacking = copy_without(offline[0], str(tmp_path / "gap"),
                           lambda topic, k: (topic == T.ERROR and 1000 <= k <= 1009)
                           or (topic == T.GAINS and k in (5, 2999)) or (topic == T.COMMANDS and k == 0))
    lines = recording_gaps(lacking)
    assert lines == [f"{T.COMMANDS}: 1 of 3000 steps missing (steps 0); the recording has a gap",
                     f"{T.ERROR}: 10 of 3000 steps missing (steps 1000-1009); the recording has a gap",
                     f"{T.GAINS}: 2 of 3000 steps missing (steps 5, 2999); the recording has a gap"]


def test_report_refuses_a_bag_with_a_gap_in_one_line_per_topic(offline, tmp_path, capsys):
    from blfanbg_ros.cli import main as cli
    lacking = copy_without(offline[0], str(tmp_path / "gap"),
                           lambda topic, k: topic in (T.ERROR, T.JOINT_STATES) and k == 7)
    capsys.readouterr()
    assert cli.main(["report", lacking]) == 1
    out, err = capsys.readouterr()
    assert out == ""  # no metrics from a bag that lacks steps
    assert err.splitlines() == [
        f"blfanbg report: error: {lacking}: {T.JOINT_STATES}: 1 of 3000 steps missing (steps 7); the recording has a gap",
        f"blfanbg report: error: {lacking}: {T.ERROR}: 1 of 3000 steps missing (steps 7); the recording has a gap"]


def test_bringup_prints_one_line_per_topic_with_a_gap(offline, tmp_path, capsys):
    from blfanbg_ros.cli.bringup import print_recording_gaps
    lacking = copy_without(offline[0], str(tmp_path / "gap"), lambda topic, k: topic == T.TORQUE and k == 2999)
    assert print_recording_gaps(offline[0], 2999) is False
    capsys.readouterr()
    assert print_recording_gaps(lacking, 2999) is True
    assert capsys.readouterr().err.splitlines() == [
        f"blfanbg bringup: error: {lacking}: {T.TORQUE}: 1 of 3000 steps missing (steps 2999); the recording has a gap"]
    # the run's own step count finds a loss at the very end that the bag alone cannot show
    assert print_recording_gaps(offline[0], 3000) is True


def test_a_recovered_bag_may_lack_only_its_torn_last_step(offline, tmp_path):
    """A recovered recording of a lockstep run, cut inside its last step: that step is on some topics only
    (simulator's and controller's alike), which is not a gap; a step before it still is."""
    for mode in ("lockstep", "realtime"):
        recovered = {"blfanbg.log_time": "receive", "blfanbg.timing.mode": mode, "blfanbg.recovered": "true",
                     "blfanbg.recovered_cut": "true"}
        torn = copy_without(offline[0], str(tmp_path / f"torn_{mode}"),
                            lambda topic, k: k == 2999 and topic in (T.DISTURBANCE, T.TORQUE, T.GAINS), recovered)
        assert recording_gaps(torn) == [], mode
        lacking = copy_without(offline[0], str(tmp_path / f"lacking_{mode}"),
                               lambda topic, k: (k == 2999 and topic == T.TORQUE) or (k == 2998 and topic == T.ERROR),
                               recovered)
        assert recording_gaps(lacking) == [f"{T.ERROR}: 1 of 2999 steps missing (steps 2998); the recording has a "
                                           "gap"], mode
        # recovered through an intact index (no cut): the same bag's last step is a gap
        assert recording_gaps(copy_without(offline[0], str(tmp_path / f"indexed_{mode}"), lambda topic, k: k == 2999
                                           and topic == T.TORQUE, {**recovered, "blfanbg.recovered_cut": "false"})) \
            == [f"{T.TORQUE}: 1 of 3000 steps missing (steps 2999); the recording has a gap"], mode


def test_ranges_text():
    assert ranges_text([3, 1, 2, 7, 9, 10]) == "1-3, 7, 9-10"
    assert ranges_text(range(0, 20, 2), limit=3) == "0, 2, 4, ..."


def test_a_commands_step_label_and_an_end_of_run_frame_are_read_from_cdr():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    cmd = Float64MultiArray(data=[1.0, 2.0])
    cmd.layout.dim = [MultiArrayDimension(label="step:6135", size=2, stride=2),
                      MultiArrayDimension(label="session:00ff", size=1, stride=1)]
    assert B.command_step_of(serialize_message(cmd)) == 6135
    cmd.layout.dim[0].label = "watchdog"
    assert B.command_step_of(serialize_message(cmd)) is None
    assert B.command_step_of(B.encode_float64_multi_array(np.zeros(2))) is None
    js = JointState()
    js.header.frame_id = T.END_OF_RUN
    assert B.frame_id_of(serialize_message(js)) == T.END_OF_RUN
    assert B.frame_id_of(B.encode_joint_state(0, ["j"], [0.0])) == ""
