"""How the report's verdicts depend on the drive reading (issue 11, item 2), on the sweep machinery.

Three parts, each run through ``blfanbg_ros.study`` (tasks of ``study.run``, a ``study.backends``
pool, sweep specs run by ``study.sweep.run_sweep`` and drawn by ``study.plot``):

- **readings table**: every run of the report again under each drive reading (``literal``,
  ``joint_side_damping``, ``rm_joint_side``, and the two ends of the flip bracket below), and the
  report's own ``verdicts`` computed from each set, so one row per claim x reading;
- **flip bracket**: the joint-side damping at which BLF-ANBG's constraint verdict on the step scenario
  flips, found by a coarse log sweep between the two feasible named readings and then geometric
  bisection of every sign change, to a stated relative resolution;
- **maps**: joint-side damping x torque limit for BLF-ANBG, big-gain and small-gain backstepping, the
  constraint-holds boundary drawn (a heat map per controller).

Joint-side damping: C_bar = mu C + c R_m (eq. 8); the joint-side damping is c R_m with c the reading's
coefficient (``core.plant.READINGS``).  A damping d other than a named reading's is run as
``drive.reading: rm_joint_side`` with ``drive.motor_damping: d`` (c = 1), in the plant and the controller's
model alike.  Nothing is tuned: the levels only choose durations and grid sizes.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from blfanbg_ros.core.schema import validate_params
from blfanbg_ros.paper import report
from blfanbg_ros.study.points import point_key
from blfanbg_ros.study.run import OK, PointTask, run_point

NAMED_READINGS = ("literal", "joint_side_damping", "rm_joint_side")
# Short names of report.verdicts' claims, in its order
CLAIM_IDS = ("5.1 switching", "Table 3 gains", "Table 4 vs SMC/PD", "Table 6 network", "Fig. 9 network",
             "4.2 constraints", "eq. 8 drive", "numbers")
CONSTRAINT_CLAIM = CLAIM_IDS.index("4.2 constraints")
DRIVE_CLAIM = CLAIM_IDS.index("eq. 8 drive")
FIXED_CLAIMS = ("numbers",)   # report.verdicts states this verdict; it is not computed from the runs
METRICS = ("rise_time_s", "settling_time_s", "error_band_rad", "jitter_rad", "overshoot_rad", "min_margin_rad",
           "saturated_fraction", "peak_torque_nm", "network_error_rms_nm", "network_f_rms_nm")
MAP_METRICS = ("min_margin_rad", "overshoot_rad", "peak_torque_nm")


@dataclass(frozen=True)
class Level:
    """What ``--sensitivity quick|full`` runs (durations in s; None: the report's own --duration)."""
    name: str
    duration: Optional[float]               # each readings-table run and each bracket run (at most --duration)
    map_duration: float                     # each map point (at most --duration)
    damping: Tuple[float, float, int]       # map and coarse-bracket grid: start, stop, num (log), N*m*s/rad
    torque_scale: Tuple[float, float, int]  # map grid, x the configs' +-20 N*m (log)
    resolution: float                       # bisection stops when hi / lo <= 1 + resolution


LEVELS = {
    "quick": Level("quick", 2.5, 1.0, (0.06, 6.0, 3), (0.5, 2.0, 3), 0.25),
    "full": Level("full", None, 3.0, (0.06, 6.0, 9), (0.5, 8.0, 5), 0.01),
}


@dataclass(frozen=True)
class Reading:
    name: str
    drive_reading: str
    motor_damping: Optional[float] = None   # N*m*s/rad; None: the config's (Table 1's R_m)

    def overrides(self) -> Dict:
        o = {"drive.reading": self.drive_reading}
        if self.motor_damping is not None:
            o["drive.motor_damping"] = [float(self.motor_damping)] * 2
        return o


config_blocks = report.config_blocks  # the report's one cache of the config files


def joint_side_damping(reading: Reading) -> float:
    """c R_m of eq. 8 under ``reading``, joint 1 of config/step.yaml, N*m*s/rad."""
    from blfanbg_ros.core.plant import READINGS
    sim = config_blocks("step.yaml")["sim"]
    rm = reading.motor_damping if reading.motor_damping is not None else sim["drive.motor_damping"][0]
    return float(READINGS[reading.drive_reading](np.asarray(sim["drive.gear_ratio"], dtype=float))[0] * rm)


def _task(config: str, overrides: Dict[str, Dict], duration: float, metrics=METRICS) -> PointTask:
    blocks = config_blocks(config)
    for node, values in overrides.items():
        raw = dict(blocks[node])
        raw.update(values)
        blocks[node] = validate_params(node, raw)
    sim, ctl = blocks["sim"], blocks["controller"]
    return PointTask(point_key(sim, ctl, duration), sim, ctl, duration, tuple(metrics))


def reading_specs() -> List[report.RunSpec]:
    """The report's runs that a reading applies to: all but the literal-eq.-8 condition (a reading itself)."""
    return [s for s in report.all_specs() if s.override != "literal"]


def reading_task(spec: report.RunSpec, reading: Reading, duration: float) -> PointTask:
    over = spec.overrides()
    return _task(spec.config, {node: {**values, **reading.overrides()} for node, values in over.items()}, duration)


IN_PROCESS_STEPS = 1_000_000   # below this many steps in all (~6 s on one core) a pool's start costs more


def _run(tasks: Sequence[PointTask], jobs: int) -> Dict[str, object]:
    """Each distinct task once: in this process (jobs <= 1, or little work) or on a study.backends local pool."""
    unique = list({t.key: t for t in tasks}.values())
    steps = sum(t.duration / t.sim["dt"] for t in unique)
    if jobs <= 1 or len(unique) <= 1 or steps < IN_PROCESS_STEPS:
        outcomes = [run_point(t) for t in unique]
    else:
        from blfanbg_ros.study.backends import LocalBackend
        from blfanbg_ros.core.warmup import warm_up
        warm_up()
        outcomes = [o for batch in LocalBackend(jobs).run(unique) for o in batch]
    out = {o.key: o for o in outcomes}
    bad = [o for o in out.values() if o.status != OK]
    if bad:
        raise RuntimeError(f"sensitivity: {len(bad)} run(s) failed, first: {bad[0].error}")
    return out


def _metrics(outcome, joints: Sequence[str]) -> Dict:
    """A study outcome in the shape report.verdicts reads (report.run_spec's metrics dict)."""
    rows = [{"name": name} | {k: v for k, v in row.items() if k != "network_f_rms_nm"}
            for name, row in zip(joints, outcome.joints)]
    return {"constraint_violated": any(r["min_margin_rad"] < 0.0 for r in rows), "joints": rows,
            "network_f_rms_nm": [row["network_f_rms_nm"] for row in outcome.joints]}


def follows_step(m: Dict) -> bool:
    """Feasibility criterion of a reading: BLF-ANBG's unit-step run rises (reaches 90 %) on every joint."""
    return all(j["rise_time_s"] is not None for j in m["joints"])


def reading_verdicts(metrics: Dict[str, Dict], reading: Reading) -> List[Tuple[str, str, str]]:
    """report.verdicts on one reading's runs; the eq. 8 claim is asked of this reading's own drive model."""
    step = metrics["step/blf_anbg"]
    out = report.verdicts({**metrics, "step/blf_anbg/literal": step})
    rise = report._fmt(step["joints"][0]["rise_time_s"])
    out[DRIVE_CLAIM] = (
        "Eq. 8 under this reading describes an arm that can follow the step",
        "holds" if follows_step(step) else "does not hold",
        f"{reading.name}: joint-side damping {joint_side_damping(reading):.4g} N*m*s/rad; BLF-ANBG step rise time "
        f"joint 1 {rise} s, final error {report._fmt(step['joints'][0]['error_band_rad'])} rad.")
    return out


# ---------------------------------------------------------------- the default-reading criterion
#
# README, *Paper notes* 2: the default is the feasible named reading closest to the behaviour the paper
# reports of its own simulation, ranked first by how many of Section 5.2's runs (Figs 5-8: BLF-ANBG, the two
# backstepping gains, SMC and PD on the step and periodic references) leave the bounds, which the paper says
# none does ("the joint outputs are all within the given constraints"), then by the mean |ln(ours/paper)| over
# every rise time Tables 3, 4 and 6 print.  A reading that leaves the bounds in a figure the paper shows
# inside them is further from it than any rise-time mismatch.  The median is printed beside the mean: the two
# need not agree, and the report says so.

def paper_rise_cells() -> Dict[Tuple[str, int], float]:
    """(report run key, joint) -> the paper's rise time, s, for every rise-time cell of Tables 3, 4 and 6.

    BLF-ANBG's Table 3 and Table 4 cells are the same run with the same printed number: it counts once."""
    cells: Dict[Tuple[str, int], float] = {}
    for table, key_of in ((report.PAPER_TABLE_3, report.key_52), (report.PAPER_TABLE_4, report.key_52),
                          (report.PAPER_TABLE_6, report.key_53)):
        for (signal, joint), row in table.items():
            for controller, printed in row.items():
                cells[(key_of(signal, controller), joint)] = printed[0]
    return cells


def figure_run_keys() -> List[str]:
    """The runs of Figs 5-8 (Section 5.2): every controller on the step and the periodic reference."""
    return [s.key for runs in report.SECTION_5_2.values() for s in runs]


@dataclass(frozen=True)
class Closeness:
    """How near one reading's runs come to what the paper reports (the default-reading criterion)."""
    reading: str
    figure_runs_outside: int       # Section 5.2 runs whose output leaves [y_min, y_max] (the paper: none)
    figure_runs: int
    mean_log_rise: float           # mean over the cells of |ln(ours / paper)|; inf if a cell never rises
    median_log_rise: float
    cells: int
    blf_anbg_step_overshoot_rad: float   # worst joint, unit step

    @property
    def rank(self) -> Tuple[int, float]:
        return (self.figure_runs_outside, self.mean_log_rise)


def closeness(reading: str, metrics: Dict[str, Dict]) -> Closeness:
    """The criterion's measures for one reading, from its runs (``_metrics`` dicts keyed by report run key)."""
    logs = []
    for (key, joint), printed in paper_rise_cells().items():
        ours = metrics[key]["joints"][joint - 1]["rise_time_s"]
        logs.append(abs(math.log(ours / printed)) if ours else math.inf)
    figures = figure_run_keys()
    outside = sum(1 for key in figures if metrics[key]["constraint_violated"])
    overshoot = max(j["overshoot_rad"] for j in metrics["step/blf_anbg"]["joints"])
    return Closeness(reading, outside, len(figures), float(np.mean(logs)), float(np.median(logs)), len(logs),
                     float(overshoot))


def criterion_pick(scores: Sequence[Closeness]) -> str:
    """The name of the closest reading: fewest figure runs outside the bounds, then the smallest mean."""
    return min(scores, key=lambda c: c.rank).reading


def reading_metrics(readings: Sequence[Reading], duration: float, jobs: int) -> Tuple[Dict[str, Dict[str, Dict]], int]:
    """(reading name -> report run key -> the run's metrics (``_metrics``), for every reading_specs() run;
    the number of distinct runs)."""
    specs = reading_specs()
    tasks = {(r.name, s.key): reading_task(s, r, duration) for r in readings for s in specs}
    done = _run(list(tasks.values()), jobs)
    joints = {s.key: config_blocks(s.config)["sim"]["joints"] for s in specs}
    return ({r.name: {s.key: _metrics(done[tasks[(r.name, s.key)].key], joints[s.key]) for s in specs}
             for r in readings}, len(done))


# ---------------------------------------------------------------- flip bracket

@dataclass
class Bracket:
    """Where BLF-ANBG's step-scenario constraint verdict flips, in joint-side damping (N*m*s/rad)."""
    grid: List[Tuple[float, bool, float]]        # coarse sweep: (damping, kept, min margin rad)
    steps: List[Tuple[float, bool, float]]       # bisection runs, in order
    intervals: List[Tuple[float, float, bool]]   # (lo, hi, kept at lo), hi / lo <= 1 + resolution
    resolution: float
    duration: float


def step_task(damping: float, duration: float) -> PointTask:
    r = Reading("d", "rm_joint_side", damping)
    return _task("step.yaml", {"sim": r.overrides(), "controller": {**r.overrides(), "controller.type": "blf_anbg"}},
                 duration, ("min_margin_rad",))


def _kept(outcome) -> Tuple[bool, float]:
    margin = min(j["min_margin_rad"] for j in outcome.joints)
    return bool(margin >= 0.0), float(margin)


def find_bracket(level: Level, duration: float, jobs: int) -> Bracket:
    start, stop, num = level.damping
    grid = [float(v) for v in np.geomspace(start, stop, num)]
    tasks = [step_task(d, duration) for d in grid]
    done = _run(tasks, jobs)
    coarse = [(d, *_kept(done[t.key])) for d, t in zip(grid, tasks)]
    steps, intervals = [], []
    for (lo, k_lo, _), (hi, k_hi, _) in zip(coarse, coarse[1:]):
        if k_lo == k_hi:
            continue
        while hi / lo > 1.0 + level.resolution:
            mid = math.sqrt(lo * hi)
            k, margin = _kept(run_point(step_task(mid, duration)))
            steps.append((mid, k, margin))
            if k == k_lo:
                lo = mid
            else:
                hi = mid
        intervals.append((lo, hi, k_lo))
    return Bracket(coarse, steps, intervals, level.resolution, duration)


# ---------------------------------------------------------------- maps

MAP_CONTROLLERS = (("blf_anbg", None, "BLF-ANBG"), ("backstepping", "big", "Big Gain backstepping"),
                   ("backstepping", "small", "Small Gain backstepping"))
AXIS_LABELS = {"drive.motor_damping": "joint-side damping, N·m·s/rad", "torque_scale": "torque limit, × ±20 N·m",
               "min_margin_rad": "min barrier margin, rad"}


def _map_spec(path: str, controller: str, level: Level) -> None:
    import yaml
    d0, d1, dn = level.damping
    s0, s1, sn = level.torque_scale
    axes = [{"param": "drive.reading", "values": ["rm_joint_side"]},
            {"param": "drive.motor_damping", "grid": {"start": d0, "stop": d1, "num": dn, "scale": "log"}},
            {"name": "torque_scale", "param": ["torque.min", "torque.max"], "mode": "scale",
             "grid": {"start": s0, "stop": s1, "num": sn, "scale": "log"}}]
    if controller == "backstepping":
        axes.append({"param": "backstepping.preset", "node": "controller", "values": ["big", "small"]})
    doc = {"base": os.path.join(report.CONFIG_DIR, "step.yaml"), "controllers": [controller],
           "duration": level.map_duration, "metrics": list(MAP_METRICS), "axes": axes}
    with open(path, "w", encoding="utf-8") as stream:
        yaml.safe_dump(doc, stream, sort_keys=False)


@dataclass
class MapResult:
    label: str
    figure: str                                   # file name, relative to the report
    kept: Dict[Tuple[float, float], bool]         # (damping, torque scale) -> every joint kept


def run_maps(out_dir: str, level: Level, jobs: int, fmt: str) -> List[MapResult]:
    from blfanbg_ros.study.backends import LocalBackend
    from blfanbg_ros.study.plot import plot_results
    from blfanbg_ros.study.store import read_results
    from blfanbg_ros.study.sweep import run_sweep
    base = os.path.join(out_dir, "sensitivity")
    os.makedirs(base, exist_ok=True)
    maps = []
    for controller in ("blf_anbg", "backstepping"):
        spec = os.path.join(base, f"map_{controller}.yaml")
        results = os.path.join(base, f"map_{controller}")
        _map_spec(spec, controller, level)
        shutil.rmtree(results, ignore_errors=True)   # the maps are made anew (a stale grid would add cells)
        run_sweep(spec, results, LocalBackend(max(1, jobs)), progress=False)
        table = read_results(results).to_pylist()
        for c, preset, label in MAP_CONTROLLERS:
            if c != controller:
                continue
            text = f'"{preset}"'   # a string axis is recorded as JSON text
            rows = [r for r in table if preset is None or r["axis.backstepping.preset"] == text]
            name = f"map_{c}{'_' + preset if preset else ''}.{fmt}"
            where = {"backstepping.preset": text} if preset else None
            plot_results(results, "drive.motor_damping", "min_margin_rad", os.path.join(out_dir, name),
                         y="torque_scale", reduce="min", where=where, title=f"{label}: constraints kept?",
                         labels=AXIS_LABELS)
            kept = {(r["axis.drive.motor_damping"], r["axis.torque_scale"]): bool(r["point_constraint_kept"])
                    for r in rows}
            maps.append(MapResult(label, name, kept))
    return maps


# ---------------------------------------------------------------- the whole section

@dataclass
class Sensitivity:
    level: Level
    duration: float
    readings: List[Reading]
    feasible: Dict[str, bool]
    table: Dict[str, List[Tuple[str, str, str]]]    # reading name -> verdicts, in CLAIM_IDS order
    bracket: Bracket
    closeness: Dict[str, Closeness]                  # feasible named readings only
    maps: List[MapResult] = field(default_factory=list)
    runs: int = 0

    def rows(self) -> List[Tuple[str, str, float, str]]:
        """(claim id, reading, joint-side damping, verdict): one per claim x reading."""
        return [(CLAIM_IDS[i], r.name, joint_side_damping(r), self.table[r.name][i][1])
                for i in range(len(CLAIM_IDS)) for r in self.readings]

    @property
    def pick(self) -> Optional[str]:
        """The default-reading criterion's choice (None if no named reading is feasible)."""
        return criterion_pick(list(self.closeness.values())) if self.closeness else None

    def across(self, i: int) -> Tuple[bool, Dict[str, str]]:
        """Whether claim i's verdict changes across the feasible readings, and the verdict of each."""
        feasible = {r.name: self.table[r.name][i][1] for r in self.readings if self.feasible[r.name]}
        return len(set(feasible.values())) > 1, feasible


def run_sensitivity(level, report_duration: float, jobs: int, out_dir: Optional[str] = None,
                    fmt: str = "png", maps: bool = True) -> Sensitivity:
    """The readings table, the flip bracket and (``maps`` and ``out_dir``) the two maps.

    ``level``: a name of LEVELS or a Level (tests use smaller ones)."""
    level = LEVELS[level] if isinstance(level, str) else level
    # never longer than the report's own runs (``blfanbg paper --duration 0.6`` stays a short smoke run)
    duration = report_duration if level.duration is None else min(level.duration, report_duration)
    if level.map_duration > report_duration:
        level = dataclasses.replace(level, map_duration=report_duration)
    bracket = find_bracket(level, duration, jobs)
    readings = [Reading(n, n) for n in NAMED_READINGS]
    for lo, hi, kept_lo in bracket.intervals:
        readings += [Reading(f"flip {'kept' if kept_lo else 'violated'} (lo)", "rm_joint_side", lo),
                     Reading(f"flip {'kept' if not kept_lo else 'violated'} (hi)", "rm_joint_side", hi)]
    per_reading, runs = reading_metrics(readings, duration, jobs)
    table, feasible, scores = {}, {}, {}
    for r in readings:
        m = per_reading[r.name]
        table[r.name] = reading_verdicts(m, r)
        feasible[r.name] = follows_step(m["step/blf_anbg"])
        if r.name in NAMED_READINGS and feasible[r.name]:
            scores[r.name] = closeness(r.name, m)
    result = Sensitivity(level, duration, readings, feasible, table, bracket, scores,
                         runs=runs + len(bracket.grid) + len(bracket.steps))
    if maps and out_dir is not None:
        result.maps = run_maps(out_dir, level, jobs, fmt)
        result.runs += sum(len(m.kept) for m in result.maps)
    return result


def headline_note(sens: Sensitivity, i: int) -> str:
    """The sentence a headline verdict gets: the reading it rests on, and whether the feasible readings agree."""
    changes, feasible = sens.across(i)
    if CLAIM_IDS[i] in FIXED_CLAIMS:
        return f"*Reading: {report.configs_reading()}; this verdict is stated by the report, not computed per reading.*"
    per = "; ".join(f"{n}: {v}" for n, v in feasible.items())
    infeasible = [r.name for r in sens.readings if not sens.feasible[r.name]]
    return (f"*Reading: {report.configs_reading()} (the default). Across the feasible readings ({sens.duration:g} s runs: "
            f"{per}) it {'CHANGES' if changes else 'does not change'}"
            + (f"; infeasible (the step is not followed): {', '.join(infeasible)}" if infeasible else "")
            + ".*")


def criterion_markdown(sens: Sensitivity) -> List[str]:
    """The default-reading criterion (README, *Paper notes* 2): its measures, its pick, and the configs' reading."""
    used = report.configs_reading()
    lines = ["### The default reading: closest to the paper's own simulation", "",
             "Criterion (README, *Paper notes* 2): among the feasible named readings, fewest of Section 5.2's "
             f"{len(figure_run_keys())} runs (Figs 5–8) leaving the bounds, which the paper says none does; then the "
             f"smallest mean |ln(ours / paper)| over the {len(paper_rise_cells())} rise times of Tables 3, 4 and 6. "
             f"Runs of {sens.duration:g} s (rise times are under 1 s).", "",
             "| reading | Figs 5–8 runs outside the bounds | mean \\|ln rise ratio\\| | median | BLF-ANBG step "
             "overshoot rad |", "|---|---|---|---|---|"]
    for c in sorted(sens.closeness.values(), key=lambda c: c.rank):
        lines.append(f"| {c.reading} | {c.figure_runs_outside} of {c.figure_runs} | {c.mean_log_rise:.3f} | "
                     f"{c.median_log_rise:.3f} | {c.blf_anbg_step_overshoot_rad:.4f} |")
    lines.append("")
    pick = sens.pick
    if pick is None:
        lines.append("**No named reading is feasible**: the criterion has nothing to choose from.")
    elif pick == used:
        lines.append(f"**Pick: {pick}**, the reading the configs use (`drive.reading: {used}`).")
    else:
        lines.append(f"**Pick: {pick}, but the configs use {used}**: the criterion and the default disagree; set "
                     f"`drive.reading: {pick}` in config/*.yaml and the schema, or say why not.")
    scores = sorted(sens.closeness.values(), key=lambda c: c.mean_log_rise)
    by_median = min(sens.closeness.values(), key=lambda c: c.median_log_rise) if scores else None
    if scores and by_median.reading != scores[0].reading:
        lines.append(f"The rise times alone do not settle it: the mean favours {scores[0].reading}, the median "
                     f"{by_median.reading}.")
    return lines + [""]


def markdown(sens: Sensitivity) -> List[str]:
    lv = sens.level
    lines = ["## Sensitivity: the drive reading", "",
             f"`--sensitivity {lv.name}`: {sens.runs} further runs; readings-table and bracket runs "
             f"{sens.duration:g} s each, map points {lv.map_duration:g} s (`blfanbg_ros/paper/sensitivity.py`, on "
             "the sweep machinery of `blfanbg_ros/study/`)."
             + (" The quick level is a smoke test: its runs are shorter than the report's, so its verdicts may "
                "differ from the headline ones; `--sensitivity full` is the study." if lv.name == "quick" else ""),
             "",
             "Joint-side damping = the coefficient on R_m in C_bar (eq. 8) times R_m. A reading is *feasible* when "
             "BLF-ANBG's unit-step run rises to 90 % on every joint (the arm can follow the step).", "",
             *criterion_markdown(sens),
             "### Flip of the constraint claim", "",
             f"BLF-ANBG on config/step.yaml ({sens.bracket.duration:g} s), joint-side damping d run as "
             "`drive.reading: rm_joint_side`, `drive.motor_damping: [d, d]`; kept = every joint's min barrier "
             f"margin >= 0. Coarse log sweep {lv.damping[0]:g}–{lv.damping[1]:g} N·m·s/rad ({lv.damping[2]} points), "
             f"then geometric bisection of each sign change to hi/lo <= {1 + sens.bracket.resolution:g}.", "",
             "| d N·m·s/rad | kept | min margin rad | from |", "|---|---|---|---|"]
    for d, k, m, src in sorted([(d, k, m, "grid") for d, k, m in sens.bracket.grid]
                               + [(d, k, m, "bisection") for d, k, m in sens.bracket.steps]):
        lines.append(f"| {d:.4g} | {'yes' if k else 'no'} | {m:+.4f} | {src} |")
    lines.append("")
    if sens.bracket.intervals:
        for lo, hi, kept_lo in sens.bracket.intervals:
            lines.append(f"**Flip bracket: [{lo:.4g}, {hi:.4g}] N·m·s/rad** (hi/lo = {hi / lo:.4f}): constraints "
                         f"{'kept' if kept_lo else 'violated'} at {lo:.4g}, {'violated' if kept_lo else 'kept'} at "
                         f"{hi:.4g}.")
    else:
        lines.append("**No flip** on the coarse grid: the step-scenario constraint verdict is the same at every "
                     "damping swept (a flip between two grid points of the same verdict would be missed).")
    lines += ["", "### Readings table", "",
              "One row per claim x reading; the verdicts are `report.verdicts` computed from each reading's runs "
              "(the eq. 8 claim asks whether this reading's drive model can follow the step).", "",
              "| claim | reading | joint-side damping N·m·s/rad | feasible | verdict |", "|---|---|---|---|---|"]
    for claim, name, damping, verdict in sens.rows():
        fixed = " (stated, not computed)" if claim in FIXED_CLAIMS else ""
        lines.append(f"| {claim} | {name} | {damping:.4g} | {'yes' if sens.feasible[name] else 'no'} | "
                     f"{verdict}{fixed} |")
    lines += ["", "Evidence of the constraint claim under each reading:", ""]
    for r in sens.readings:
        lines.append(f"- {r.name}: {sens.table[r.name][CONSTRAINT_CLAIM][2]}")
    lines += ["", "### Maps: joint-side damping × torque limit", "",
              f"config/step.yaml, {lv.map_duration:g} s per point, `drive.reading: rm_joint_side` with "
              "`drive.motor_damping` the joint-side damping, torque limits scaled from ±20 N·m; colour: the min "
              "barrier margin over the joints, × where a constraint is left, red line: the boundary "
              "(`study/plot.py`). The dt × gain-scale map (the discrete-time limit) is the rate study's: "
              "docs/rate_study.md.", ""]
    for m in sens.maps:
        ds = sorted({d for d, _ in m.kept})
        ss = sorted({s for _, s in m.kept})
        lines += [f"#### {m.label}", "", f"![{m.label}]({m.figure})", "",
                  "| torque limit \\ d | " + " | ".join(f"{d:.3g}" for d in ds) + " |", "|---|" + "---|" * len(ds)]
        for s in ss:
            lines.append(f"| ±{20 * s:.3g} N·m | " + " | ".join("kept" if m.kept[(d, s)] else "×" for d in ds) + " |")
        lines.append("")
    return lines


def as_json(sens: Sensitivity) -> Dict:
    b = sens.bracket
    return {"level": sens.level.name, "duration_s": sens.duration, "runs": sens.runs,
            "default_reading": {"used": report.configs_reading(), "pick": sens.pick,
                                "closeness": [dataclasses.asdict(c) for c in sens.closeness.values()]},
            "readings": [{"name": r.name, "drive_reading": r.drive_reading, "motor_damping": r.motor_damping,
                          "joint_side_damping": joint_side_damping(r), "feasible": sens.feasible[r.name]}
                         for r in sens.readings],
            "table": [{"claim": c, "reading": n, "joint_side_damping": d, "verdict": v} for c, n, d, v in sens.rows()],
            "bracket": {"intervals": [{"lo": lo, "hi": hi, "kept_at_lo": k} for lo, hi, k in b.intervals],
                        "resolution": b.resolution, "duration_s": b.duration,
                        "runs": [{"damping": d, "kept": k, "min_margin_rad": m} for d, k, m in b.grid + b.steps]},
            "maps": [{"controller": m.label, "figure": m.figure,
                      "kept": [{"damping": d, "torque_scale": s, "kept": k} for (d, s), k in sorted(m.kept.items())]}
                     for m in sens.maps]}
