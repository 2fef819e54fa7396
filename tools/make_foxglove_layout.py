"""Write config/foxglove/blfanbg_layout.json, the Foxglove layout of the live view (``blfanbg bringup --foxglove``).

``python tools/make_foxglove_layout.py`` (needs foxglove-sdk, whose ``foxglove.layouts`` writes the format).
Left: the 3D panel, the URDF from the ``/robot_description`` channel posed by the ``/tf`` frames.  Right: one
plot per joint of the paper arm (q with q_d and the bounds y_min, y_max), then the errors e1, the sent
torque tau_s and the unsaturated tau, and the gains dk1, dk2 (every joint, one series per array index).
The channels are core.foxglove_view's (the field meanings: core.topics.FIELDS).  test/core/test_foxglove_view.py
checks that the shipped file is what this script writes.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from blfanbg_ros.core import topics  # noqa: E402
from blfanbg_ros.core.foxglove_view import DESCRIPTION_TOPIC  # noqa: E402

TARGET = os.path.join(ROOT, "config", "foxglove", "blfanbg_layout.json")
JOINTS = ("joint1", "joint2")  # the paper arm; for another arm, add plots or use the by-index ones


def layout():
    import foxglove.layouts as fl

    def series(topic, path, label, style="solid", expand=False):
        return fl.PlotSeries(value=f"{topic}.{path}", label=label, line_style=style,
                             array_expansion="byIndex" if expand else None)

    def plot(title, paths, y_label):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, y_axis_label=y_label, show_legend=True))

    joint_plots = [plot(f"{name}: q, q_d and the bounds", [
        series(topics.JOINT_STATES, f"position[{i}]", "q"),
        series(topics.REFERENCE, f"position[{i}]", "q_d", "dashed"),
        series(topics.BOUNDS_LOWER, f"position[{i}]", "y_min", "dotted"),
        series(topics.BOUNDS_UPPER, f"position[{i}]", "y_max", "dotted")], "rad") for i, name in enumerate(JOINTS)]
    signal_plots = [
        plot("errors e1 = q - q_d", [series(topics.ERROR, "position", "e1", expand=True)], "rad"),
        plot("torque: tau_s sent, tau unsaturated", [series(topics.TORQUE, "effort", "tau_s", expand=True),
                                                     series(topics.TORQUE, "position", "tau", "dashed", True)], "N*m"),
        plot("gains dk1, dk2", [series(topics.GAINS, "position", "dk1", expand=True),
                                series(topics.GAINS, "velocity", "dk2", "dashed", True)], "1/s"),
    ]
    three_d = fl.ThreeDeePanel(title="arm (URDF from /robot_description, frames from /tf)", config=fl.ThreeDeeConfig(
        follow_tf="base_link",
        layers={"grid": fl.BaseRendererGridLayerSettings(),
                "urdf": fl.BaseRendererUrdfLayerSettings(source_type="topic", topic=DESCRIPTION_TOPIC)}))
    plots = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in joint_plots + signal_plots])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=three_d), fl.SplitItem(proportion=1, content=plots)]))


def text() -> str:
    import json
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + "\n"


def main() -> int:
    os.makedirs(os.path.dirname(TARGET), exist_ok=True)
    with open(TARGET, "w", encoding="utf-8") as stream:
        stream.write(text())
    print(f"wrote {os.path.relpath(TARGET, ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
