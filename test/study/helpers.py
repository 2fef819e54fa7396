"""A tiny sweep spec for the study tests (short runs: a few points of 0.05 s)."""

from conftest import config


def tiny_spec(tmp_path, name="tiny.yaml", damping=(6.0, 0.5), controllers=("blf_anbg", "smc"), duration=0.05):
    path = tmp_path / name
    path.write_text(f"""base: {config("step.yaml")}
controllers: [{", ".join(controllers)}]
duration: {duration}
metrics: [rise_time_s, overshoot_rad, min_margin_rad, peak_torque_nm]
axes:
  - param: drive.reading
    values: [rm_joint_side]
  - param: drive.motor_damping
    values: [{", ".join(str(d) for d in damping)}]
""")
    return str(path)


def data_columns(table):
    """Everything but the bookkeeping columns (which invocation wrote a row)."""
    from blfanbg_ros.study.store import BOOKKEEPING
    return table.drop_columns(list(BOOKKEEPING))
