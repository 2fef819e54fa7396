"""run_sweep on the local pool and in-process: rows, metrics, resume, recorded failures."""

import numpy as np
import pytest

from blfanbg_ros.core.metrics import run_metrics
from blfanbg_ros.core.simulation import scenario_from_params, simulate
from blfanbg_ros.study import run as run_mod
from blfanbg_ros.study.backends import LocalBackend
from blfanbg_ros.study.errors import SpecError
from blfanbg_ros.study.points import expand
from blfanbg_ros.study.spec import load_spec
from blfanbg_ros.study.store import param_column, parts, read_results
from blfanbg_ros.study.sweep import run_sweep

from .helpers import data_columns, tiny_spec


class InProcess:
    """A backend that runs the points here, one batch each (for tests that patch the run)."""
    name = "inprocess"

    def describe(self):
        return "in process"

    def slots(self, tasks):
        return 1

    def run(self, tasks):
        for t in tasks:
            yield [run_mod.run_point(t)]


def test_local_sweep_rows_hold_the_metrics_and_full_parameters_of_each_point(tmp_path):
    path, out = tiny_spec(tmp_path), str(tmp_path / "res")
    s = run_sweep(path, out, LocalBackend(2), progress=False)
    assert (s.points, s.skipped, s.ran, s.errors, s.nonfinite) == (4, 0, 4, 0, 0)
    t = read_results(out)
    assert t.num_rows == 4 * 2
    rows = t.to_pylist()
    for point in expand(load_spec(path)):
        mine = [r for r in rows if r["key"] == point.key]
        assert [r["joint"] for r in mine] == ["joint1", "joint2"]
        result = simulate(scenario_from_params("x", point.sim, point.ctl), duration=point.duration)
        m = run_metrics(result, point.ctl["metrics.steady_start"], point.ctl["metrics.jitter_window"])
        for r, j in zip(mine, m.joints):
            assert (r["overshoot_rad"], r["min_margin_rad"], r["peak_torque_nm"]) == \
                (j.overshoot_rad, j.min_margin_rad, j.peak_torque_nm)  # the same run, bit for bit
            assert r["constraint_kept"] == (j.min_margin_rad >= 0.0)
            assert r["status"] == "ok" and r["error"] is None
            assert r["version"] == "0.1.0" and r["reading"] == "rm_joint_side"
            assert r["controller"] == point.controller and r["point"] == point.index
        for name, value in point.sim.items():
            assert mine[0][param_column("sim", name)] == value
        for name, value in point.ctl.items():
            assert mine[0][param_column("controller", name)] == value
    assert "jitter_rad" not in t.column_names  # only the metrics the spec keeps
    assert len(parts(out)) == 1  # compacted at the end


def test_a_rerun_runs_only_the_missing_points_and_keeps_the_finished_ones(tmp_path):
    out = str(tmp_path / "res")
    first = run_sweep(tiny_spec(tmp_path, "a.yaml", damping=(6.0,)), out, InProcess(), progress=False)
    before = read_results(out)
    assert first.ran == 2
    again = run_sweep(tiny_spec(tmp_path, "a.yaml", damping=(6.0,)), out, InProcess(), progress=False)
    assert (again.skipped, again.ran) == (2, 0)
    assert read_results(out).equals(before)
    wider = run_sweep(tiny_spec(tmp_path, "b.yaml", damping=(6.0, 0.5)), out, InProcess(), progress=False)
    assert (wider.points, wider.skipped, wider.ran) == (4, 2, 2)
    after = read_results(out)
    assert after.num_rows == 8
    old = {(r["key"], r["joint"]): r for r in before.to_pylist()}
    kept = [r for r in after.to_pylist() if (r["key"], r["joint"]) in old]
    assert len(kept) == 4 and all(r["sweep_run"] == old[(r["key"], r["joint"])]["sweep_run"] for r in kept)


def test_a_point_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    path, out = tiny_spec(tmp_path), str(tmp_path / "res")
    doomed = expand(load_spec(path))[1].key
    real = run_mod.PointTask

    def run_point(task: real):
        if task.key == doomed:
            task = real(task.key, {**task.sim, "dt": "not a period"}, task.ctl, task.duration, task.metrics)
        return original(task)
    original = run_mod.run_point
    monkeypatch.setattr(run_mod, "run_point", run_point)
    s = run_sweep(path, out, InProcess(), progress=False)
    assert (s.ran, s.errors) == (4, 1)
    rows = read_results(out).to_pylist()
    bad = [r for r in rows if r["key"] == doomed]
    assert len(bad) == 2 and all(r["status"] == "error" and r["error"].startswith("TypeError: ") for r in bad)
    assert all(r["overshoot_rad"] is None and r["constraint_kept"] is None for r in bad)
    assert all(r["status"] == "ok" for r in rows if r["key"] != doomed)
    assert run_sweep(path, out, InProcess(), progress=False).ran == 0  # recorded: not run again


def test_a_point_that_goes_non_finite_is_recorded_as_such(tmp_path):
    """dt = 0.01 s with the paper's gains and the limits raised: the discrete loop diverges."""
    path = tmp_path / "nf.yaml"
    base = open(tiny_spec(tmp_path, controllers=("backstepping",), duration=0.2)).read()
    path.write_text(base.split("axes:")[0] + """axes:
  - param: dt
    values: [0.0001, 0.01]
  - name: torque_scale
    param: [torque.min, torque.max]
    mode: scale
    values: [100000.0]
""")
    out = str(tmp_path / "res")
    s = run_sweep(str(path), out, InProcess(), progress=False)
    assert (s.ran, s.nonfinite, s.errors) == (2, 1, 0)
    rows = read_results(out).to_pylist()
    bad = [r for r in rows if r["status"] == "nonfinite"]
    assert bad and all(r["axis.dt"] == 0.01 and "non-finite from t =" in r["error"] for r in bad)
    assert all(r["point_constraint_kept"] is None for r in bad)
    assert all(np.isfinite(r["peak_torque_nm"]) for r in rows if r["status"] == "ok")


def test_every_point_is_validated_before_any_run(tmp_path):
    path = tmp_path / "late.yaml"
    path.write_text(open(tiny_spec(tmp_path)).read().replace("values: [6.0, 0.5]", "values: [6.0, 0.5, -2.0]"))
    out = tmp_path / "res"
    with pytest.raises(SpecError, match=r"point 2 \(controller=blf_anbg, drive.reading=rm_joint_side, "
                                        r"drive.motor_damping=-2.0\): blfanbg_sim: drive.motor_damping"):
        run_sweep(str(path), str(out), InProcess(), progress=False)
    assert not out.exists()  # nothing ran, nothing was written


def test_in_process_and_local_pool_give_the_same_table(tmp_path):
    path = tiny_spec(tmp_path, damping=(6.0,))
    run_sweep(path, str(tmp_path / "a"), InProcess(), progress=False)
    run_sweep(path, str(tmp_path / "b"), LocalBackend(2), progress=False)
    assert data_columns(read_results(str(tmp_path / "a"))).equals(data_columns(read_results(str(tmp_path / "b"))))


def test_a_journal_line_torn_by_a_kill_is_not_recorded_and_a_left_journal_becomes_a_part(tmp_path):
    from blfanbg_ros.study import store
    from blfanbg_ros.study.run import OK, PointOutcome
    spec = load_spec(tiny_spec(tmp_path))
    points = expand(spec)
    ctx = store.RowContext(spec, store.results_schema(spec, points), "test")
    out = str(tmp_path / "res")
    journal = store.Journal(out, ctx.schema, flush_points=3)
    rows = [store.rows_for(ctx, p, PointOutcome(p.key, OK, None, [{"min_margin_rad": 0.1, "rise_time_s": None,
                                                                    "overshoot_rad": 0.0, "peak_torque_nm": 1.0}] * 2))
            for p in points]
    journal.append(rows[0], 1)
    journal.append(rows[1], 1)
    with open(store.journals(out)[0], "ab") as stream:  # the next batch, killed half-way through its write
        stream.write(b'[{"key": "' + points[2].key.encode())
    assert store.parts(out) == [] and store.done_keys(out) == {points[0].key, points[1].key}
    assert read_results(out).num_rows == 4
    store.recover_journals(out, ctx.schema)  # what a rerun does first
    assert store.journals(out) == [] and len(store.parts(out)) == 1
    assert read_results(out).schema == ctx.schema and read_results(out).num_rows == 4
    journal = store.Journal(out, ctx.schema, flush_points=2)
    journal.append(rows[2] + rows[3], 2)  # reaches flush_points: a part, and the journal gone
    assert store.journals(out) == [] and len(store.parts(out)) == 2 and read_results(out).num_rows == 8


def test_points_run_in_threads_of_one_worker_do_not_share_a_record(tmp_path):
    """run_point reuses a record per thread (a Dask worker may run points in several): two threads running
    different points at once get exactly what each gets alone."""
    import threading
    spec = load_spec(tiny_spec(tmp_path))
    tasks = [run_mod.PointTask(p.key, p.sim, p.ctl, p.duration, spec.metrics) for p in expand(spec)][:2]
    alone = [run_mod.run_point(t).joints for t in tasks]
    got = {}

    def worker(i):
        for _ in range(10):
            got.setdefault(i, []).append(run_mod.run_point(tasks[i]).joints)
    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for i in range(2):
        assert got[i] == [alone[i]] * 10


def test_a_point_too_long_for_memory_is_refused_before_its_record_is_made(monkeypatch):
    """The reusable record takes simulate's own step count and its memory refusal (simulation.run_steps), so a
    point whose series could not fit comes back as an error naming the rule, with nothing allocated for it."""
    from blfanbg_ros.core.schema import validate_params
    records = []  # np.empty is numpy's own (patched for everyone): keep only the calls shaped like a record
    real = np.empty
    monkeypatch.setattr(np, "empty", lambda shape, *a, **k: (records.append(shape) if np.ndim(shape) == 1 and
                                                             len(shape) == 3 else None) or real(shape, *a, **k))
    sim, ctl = validate_params("sim", {}), validate_params("controller", {})
    out = run_mod.run_point(run_mod.PointTask("huge", sim, ctl, 1e9, ("rise_time_s",)))
    assert out.status == run_mod.ERROR and "GiB of series per run" in out.error, out.error
    assert records == []
