"""blfanbg bringup runs every shipped config end to end and stops its nodes cleanly."""

from __future__ import annotations

import glob
import os
import re

import pytest

from conftest import CONFIG
from blfanbg_ros.core import topics as T
from blfanbg_ros.core.topics import RECORDED
from blfanbg_ros.ros import shm
from ros_probe import wait_exit

CONFIGS = sorted(os.path.basename(p) for p in glob.glob(os.path.join(CONFIG, "*.yaml")))


def test_every_config_is_covered():
    assert {"step.yaml", "periodic.yaml", "step_table5.yaml", "periodic_table5.yaml", "planar3_step.yaml"} <= set(CONFIGS)


@pytest.mark.parametrize("name", CONFIGS)
def test_bringup_completes(ros_env, tmp_path, name):
    """Every shipped config runs in lockstep, and its metrics equal blfanbg simulate's."""
    import json

    from blfanbg_ros.core.metrics import run_metrics
    from blfanbg_ros.core.simulation import load_scenario, simulate

    out_json = tmp_path / "m.json"
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, name), "--duration", "0.05",
                          "--json", str(out_json))
    rc, out, err = wait_exit(proc, timeout=120)
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(os.path.splitext(name)[0] + " / ")
    assert lines[1].split()[0] == "joint"
    scenario = load_scenario(os.path.join(CONFIG, name))
    assert f"lockstep: {int(round(0.05 / scenario.dt))} steps" in out  # 500 at 1e-4 s, 50 at 1 kHz
    assert err == ""  # quiet when stderr is not a terminal
    c = scenario.controller
    offline = run_metrics(simulate(scenario, duration=0.05), c["metrics.steady_start"], c["metrics.jitter_window"])
    assert json.loads(out_json.read_text()) == json.loads(json.dumps(offline.as_dict()))


def test_bringup_controller_option_beats_the_configs_own_block(ros_env, tmp_path):
    """--controller reaches the node although step.yaml's blfanbg_controller block names blf_anbg (a -p
    would lose to that block: rcl files -p under /**), so the run equals the offline run of that controller."""
    import json

    from blfanbg_ros.core.metrics import run_metrics
    from blfanbg_ros.core.simulation import load_scenario, simulate

    out_json = tmp_path / "m.json"
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0.2",
                          "--controller", "pd_gravity", "--json", str(out_json))
    rc, out, err = wait_exit(proc, timeout=120)
    assert rc == 0, err

    def offline(name):
        sc = load_scenario(os.path.join(CONFIG, "step.yaml"), {"controller": {"controller.type": name}})
        c = sc.controller
        m = run_metrics(simulate(sc, duration=0.2), c["metrics.steady_start"], c["metrics.jitter_window"])
        return json.loads(json.dumps(m.as_dict()))
    measured = json.loads(out_json.read_text())
    assert measured == offline("pd_gravity")
    assert measured != offline("blf_anbg")  # the two differ within 0.2 s, so a silent blf_anbg run would fail


def test_bringup_rejects_a_bad_config_before_starting(ros_env, tmp_path):
    bad = tmp_path / "bad.yaml"
    text = open(os.path.join(CONFIG, "step.yaml"), encoding="utf-8").read()
    bad.write_text(text.replace("beta: [0.5, 0.5]", "beta: [1.5, 0.5]"), encoding="utf-8")
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", str(bad), "--duration", "0.05")
    rc, out, err = wait_exit(proc, timeout=60)
    assert rc == 2
    assert "gains.surface1.beta" in err and "(0, 1)" in err


def test_bringup_rejects_an_unknown_controller(ros_env):
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0.05",
                          "--controller", "no_such_controller")
    rc, out, err = wait_exit(proc, timeout=60)
    assert rc == 2
    assert "controller.type" in err


def test_docs_list_every_topic_and_node_parameter():
    from blfanbg_ros.core import schema
    from blfanbg_ros.core import topics

    text = open(os.path.join(os.path.dirname(CONFIG), "docs", "ros.md"), encoding="utf-8").read()
    for topic, msg_type in topics.TYPES.items():
        assert f"| `{topic}` | `{msg_type}` |" in text, topic
    for p in list(schema.params_for("sim", "node").values()) + list(schema.params_for("controller", "node").values()):
        assert f"`{p.name}`" in text, p.name


def test_bringup_interrupted_prints_the_run_so_far(ros_env):
    import signal

    from sensor_msgs.msg import JointState
    from ros_probe import Probe

    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0")
    # interrupt once the run has stepped (a fixed 4 s sleep was not always enough beside another test's nodes:
    # with no step recorded there is no table to print), plus a moment so that both nodes hold a step
    with Probe() as probe:
        states = probe.collect(JointState, T.JOINT_STATES, qos=10)
        assert probe.spin_until(lambda: len(states) >= 3, 120, [proc]), "the run did not step"
        probe.spin_until(lambda: False, 0.2)
    os.killpg(proc.pid, signal.SIGINT)  # bringup's own group: it stops the nodes itself, in order
    rc, out, err = wait_exit(proc, timeout=60)
    assert rc == 130, err
    assert out.splitlines()[1].split()[0] == "joint"
    assert re.search(r"lockstep: \d+ steps", out)


@pytest.mark.serial
def test_bringup_record(ros_env, tmp_path):
    import yaml

    bag = tmp_path / "bag"
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0.5",
                          "--record", str(bag))
    rc, out, err = wait_exit(proc, timeout=180)
    assert rc == 0, err
    assert f"recorded to {bag}" in out
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    # 5000 lockstep steps, ~11 messages each at full lockstep speed: the recorder must drop none.
    # states 0..5000 (the last one the final state), plus any the simulator re-sent for an overdue answer
    resent = int((re.search(r"lockstep: 5000 steps, (\d+) states re-sent", out) or [0, 0])[1])
    assert counts["/joint_states"] == 5001 + resent
    assert 5001 <= counts["/effort_controller/commands"] <= 5001 + resent  # a repeated state is answered again
    assert counts["/blfanbg_sim/disturbance"] == 5000
    assert counts["/clock"] == 501                                          # every 10th step, 0..5000
    for topic in ("/blfanbg_controller/reference", "/blfanbg_controller/bounds/lower",
                  "/blfanbg_controller/bounds/upper", "/blfanbg_controller/error", "/blfanbg_controller/gains",
                  "/blfanbg_controller/network_estimate", "/blfanbg_controller/torque"):
        assert counts[topic] == 5001, topic                               # one per control step: nothing dropped
    assert sorted(counts) == sorted(RECORDED)
    # issue 12 item 4: the recorder's summary is kept beside the bag, and it saw no loss
    summary = (bag / "recorder.log").read_text()
    assert summary.count("0 lost (DDS), 0 missing (sequence gaps)") == len(RECORDED), summary
    # issue 4: the report of a lockstep ROS bag equals `blfanbg simulate` of the same config
    import json

    from blfanbg_ros import bag as B
    from blfanbg_ros.cli import main as cli
    from blfanbg_ros.core.timeline import ns_of_step
    assert cli.main(["report", str(bag), "--out", str(tmp_path / "report")]) == 0
    assert cli.main(["simulate", os.path.join(CONFIG, "step.yaml"), "--duration", "0.5",
                     "--json", str(tmp_path / "offline.json"), "--bag", str(tmp_path / "offline")]) == 0
    from_bag = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert from_bag == json.loads((tmp_path / "offline.json").read_text())
    # issue 12 item 5: the ROS bag carries the offline bag's custom_data (the same run: the same values)
    offline = B.read_metadata_yaml(str(tmp_path / "offline"))["custom_data"]
    ros = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    for key in ("blfanbg.controller", "blfanbg.scenario", "blfanbg.params_sha256", "blfanbg.version"):
        assert ros[key] == offline[key], key
    assert (ros["blfanbg.controller"], ros["blfanbg.scenario"], ros["blfanbg.timing.mode"]) == ("blf_anbg", "step", "lockstep")
    # and each command's log_time is the sim time of the step it answers (its step:<k> label), every one
    from blfanbg_ros.core.simulation import load_scenario
    dt = load_scenario(os.path.join(CONFIG, "step.yaml")).dt
    commands = [(lt, B.command_step_of(data)) for _, _, lt, _, data in B.iter_raw(str(bag), [T.COMMANDS])]
    assert len(commands) == counts[T.COMMANDS] and all(k is not None for _, k in commands)
    assert [lt for lt, _ in commands] == [ns_of_step(k, dt) for _, k in commands]
    assert {k for _, k in commands} == set(range(5001))


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs: a bag fills it within a fraction of a second (needs mount rights, else skipped)."""
    import subprocess

    where = tmp_path / "tiny"
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.serial
def test_full_disk_fails_the_recording_not_the_run(ros_env, tiny_disk):
    """The disk fills mid-run: the recorder says so and exits 1, the run goes on to its end, bringup exits 1."""
    bag = tiny_disk / "bag"
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0.5",
                          "--record", str(bag))
    rc, out, err = wait_exit(proc, timeout=180)
    assert rc == 1, err
    assert re.search(r"lockstep: 5000 steps", out), out       # the control loop ran to the end
    assert "joint1" in out and "joint2" in out                 # and its metrics table was printed
    assert f"recording to {bag} failed: the recorder exited with status 1" in err, err
    assert "No space left on device" in err or "disk full" in err, err
    assert "recorded to" not in out


def _processes_in_domain(domain_id):
    """pids of live processes started with this ROS_DOMAIN_ID (from /proc/PID/environ), except us."""
    needle = f"\0ROS_DOMAIN_ID={domain_id}\0".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if needle in b"\0" + f.read():
                    pids.append(int(entry))
        except OSError:
            continue
    return pids


@pytest.mark.serial
def test_bringup_leaves_no_process_and_no_shm_file_behind(ros_env, tmp_path):
    """Checked here without the fixture's clean-up: the nodes exit on their own and remove their Fast DDS
    segments (the fixture's SIGKILL and unlink are only a safety net for tests that kill on purpose)."""
    from conftest import shm_files

    before = shm_files()
    proc = ros_env.python("blfanbg_ros.cli.main", "bringup", os.path.join(CONFIG, "step.yaml"), "--duration", "0.05",
                          "--record", str(tmp_path / "bag"))
    rc, out, err = wait_exit(proc, timeout=120)
    assert rc == 0, err
    assert _processes_in_domain(ros_env.domain_id) == []
    left = (shm_files() - before) - shm.referenced_shm()  # files of other live processes are theirs
    assert left == set(), left
