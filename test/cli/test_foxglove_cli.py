"""``blfanbg bringup --foxglove``: refused in one line, before any node starts, without foxglove-sdk or with a
bad port (the live view itself: test/ros/test_foxglove.py)."""

import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_bringup_foxglove_without_the_sdk_is_refused_in_one_line_before_anything_starts(monkeypatch, capsys):
    from blfanbg_ros.cli import bringup
    from blfanbg_ros.cli.main import main
    from blfanbg_ros.ros import foxglove_bridge_node

    monkeypatch.setattr(foxglove_bridge_node, "foxglove_available", lambda: False)
    started = []
    monkeypatch.setattr(bringup, "NodeProcess", lambda *a, **k: started.append(a))
    assert main(["bringup", os.path.join(ROOT, "config", "step.yaml"), "--foxglove"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "blfanbg bringup: error: --foxglove: foxglove-sdk is not installed (pip install foxglove-sdk)"
    assert not started
    monkeypatch.setattr(foxglove_bridge_node, "foxglove_available", lambda: True)
    assert main(["bringup", os.path.join(ROOT, "config", "step.yaml"), "--foxglove", "--foxglove-port", "70000"]) == 2
    assert "--foxglove-port: 70000" in capsys.readouterr().err and not started
