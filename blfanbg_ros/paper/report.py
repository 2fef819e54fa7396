"""Rerun the paper's Section 5 and judge its claims (used by ``blfanbg paper``).

Runs are independent, so they go to a process pool (both cores).  Each worker
computes the metrics at full rate and returns the series decimated to 1 ms for
the figures, which the same pool draws as soon as their runs are done
(:func:`run_all` with a :class:`FigurePlan`).  Nothing here is tuned: every run
uses the shipped config files, which hold Table 1/2/5 and Section 5 values and
our documented readings.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from blfanbg_ros import __version__
from blfanbg_ros.core.metrics import run_metrics, steady_window
from blfanbg_ros.core.schema import shipped_config_dir
from blfanbg_ros.core.simulation import SERIES, load_scenario, simulate

CONFIG_DIR = shipped_config_dir()

UNSATURATED = {"torque.min": [-1e6, -1e6], "torque.max": [1e6, 1e6]}
LITERAL = {"drive.reading": "literal"}


# drive.reading -> how the report states it (C_bar of eq. 8)
READING_TEXT = {"rm_joint_side": "C_bar = mu C + R_m (Table 1's R_m taken as the joint-side damping)",
                "joint_side_damping": "C_bar = mu C + mu R_m (Table 1's R_m taken as reflected to the joint)",
                "literal": "C_bar = mu C + R_m / mu (eq. 8 as printed)"}


@functools.lru_cache(maxsize=None)
def _config_blocks(config: str) -> Dict[str, Dict]:
    from blfanbg_ros.core.schema import load_params_file
    return load_params_file(os.path.join(CONFIG_DIR, config))


def config_blocks(config: str) -> Dict[str, Dict]:
    """The validated blocks of config/``config``, parsed once per process (a report asks for the same few
    files dozens of times); a copy, free to change."""
    return copy.deepcopy(_config_blocks(config))


def configs_reading() -> str:
    """The drive reading of the report's runs: ``drive.reading`` of config/step.yaml (the paper configs agree)."""
    return _config_blocks("step.yaml")["sim"]["drive.reading"]


@dataclass(frozen=True)
class RunSpec:
    key: str
    config: str          # file name in config/
    controller: str      # controller.type
    preset: str = ""     # backstepping.preset
    override: str = ""   # "", "unsaturated" or "literal"

    def overrides(self) -> Dict[str, Dict]:
        both: Dict = {}
        if self.override == "unsaturated":
            both.update(UNSATURATED)
        if self.override == "literal":
            both.update(LITERAL)
        ctl = dict(both)
        ctl["controller.type"] = self.controller
        if self.preset:
            ctl["backstepping.preset"] = self.preset
        return {"sim": dict(both), "controller": ctl}


def _spec(config, controller, preset="", override=""):
    label = controller + (f"_{preset}" if preset else "")
    key = f"{config.split('.')[0]}/{label}" + (f"/{override}" if override else "")
    return RunSpec(key, config, controller, preset, override)


SECTION_5_1 = [_spec("step.yaml", c) for c in ("blf_anbg", "blf_error_gain", "blf_rate_gain")]
SECTION_5_2 = {sig: [_spec(f"{sig}.yaml", "blf_anbg"), _spec(f"{sig}.yaml", "backstepping", "big"),
                     _spec(f"{sig}.yaml", "backstepping", "small"), _spec(f"{sig}.yaml", "smc"),
                     _spec(f"{sig}.yaml", "pd_gravity")] for sig in ("step", "periodic")}
SECTION_5_3 = {sig: [_spec(f"{sig}_table5.yaml", c) for c in ("blf_anbg", "blf_gss", "smc", "pd_gravity")]
               for sig in ("step", "periodic")}
CONDITIONS = [_spec("step.yaml", "blf_anbg", override="unsaturated"),
              _spec("periodic.yaml", "blf_anbg", override="unsaturated"),
              _spec("step.yaml", "blf_anbg", override="literal"),
              _spec("step.yaml", "backstepping", "big", override="unsaturated")]


def all_specs() -> List[RunSpec]:
    specs = list(SECTION_5_1)
    for group in (SECTION_5_2, SECTION_5_3):
        for runs in group.values():
            specs += runs
    specs += CONDITIONS
    unique: Dict[str, RunSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    return list(unique.values())


# The paper's numbers: (signal, joint) -> {controller label: (rise s, band rad, jitter rad or None)}
PAPER_TABLE_3 = {
    ("step", 1): {"blf_anbg": (0.1865, 0.0013, 0.0005), "backstepping_big": (0.1525, 0.0095, 0.032),
                  "backstepping_small": (0.6653, 0.0059, 0.0002)},
    ("step", 2): {"blf_anbg": (0.1894, 0.0011, 0.00054), "backstepping_big": (0.1503, 0.0065, 0.0035),
                  "backstepping_small": (0.6712, 0.0004, 0.0001)},
    ("periodic", 1): {"blf_anbg": (0.1255, 0.0013, 0.0007), "backstepping_big": (0.1244, 0.0342, 0.0022),
                      "backstepping_small": (0.2312, 0.0011, 0.0001)},
    ("periodic", 2): {"blf_anbg": (0.1269, 0.0009, 0.00011), "backstepping_big": (0.1255, 0.0296, 0.00025),
                      "backstepping_small": (0.2716, 0.0005, 0.00001)},
}
PAPER_TABLE_4 = {
    ("step", 1): {"blf_anbg": (0.1865, 0.0013), "smc": (0.267, 0.002), "pd_gravity": (0.5041, 0.0021)},
    ("step", 2): {"blf_anbg": (0.1894, 0.0011), "smc": (0.296, 0.002), "pd_gravity": (0.6201, 0.0011)},
    ("periodic", 1): {"blf_anbg": (0.1255, 0.0013), "smc": (0.1956, 0.0023), "pd_gravity": (0.3913, 0.0067)},
    ("periodic", 2): {"blf_anbg": (0.1269, 0.0009), "smc": (0.2154, 0.0021), "pd_gravity": (0.4541, 0.0024)},
}
PAPER_TABLE_6 = {
    ("step", 1): {"blf_anbg": (0.1562, 0.0005), "blf_gss": (0.1506, 0.0006), "smc": (0.2817, 0.0016),
                  "pd_gravity": (0.4634, 0.0014)},
    ("step", 2): {"blf_anbg": (0.1552, 0.0005), "blf_gss": (0.1496, 0.0007), "smc": (0.2142, 0.002),
                  "pd_gravity": (0.5652, 0.0012)},
    ("periodic", 1): {"blf_anbg": (0.1247, 0.0002), "blf_gss": (0.1235, 0.0004), "smc": (0.2721, 0.0017),
                      "pd_gravity": (0.4254, 0.0054)},
    ("periodic", 2): {"blf_anbg": (0.1223, 0.0003), "blf_gss": (0.1269, 0.0006), "smc": (0.3256, 0.0022),
                      "pd_gravity": (0.4481, 0.0047)},
}
LABELS = {"blf_anbg": "BLF-ANBG", "blf_gss": "BLF-GSS", "blf_error_gain": "error gain (eq. 18)",
          "blf_rate_gain": "rate gain (eq. 19)", "backstepping_big": "Big Gain", "backstepping_small": "Small Gain",
          "smc": "SMC", "pd_gravity": "PD"}


@dataclass
class Decimated:
    """A SimResult-like object, decimated for plotting; metrics were computed at full rate."""
    scenario: str
    controller: str
    joints: List[str]
    dt: float
    t: np.ndarray
    tau_min: np.ndarray
    tau_max: np.ndarray
    duration: float = 0.0
    series: Dict[str, np.ndarray] = field(default_factory=dict)

    def __getattr__(self, name):
        series = self.__dict__.get("series", {})
        if name in series:
            return series[name]
        raise AttributeError(name)


def run_spec(spec: RunSpec, duration: float, every: int = 10):
    """Worker: one run -> (key, metrics dict, Decimated, wall seconds)."""
    t0 = time.perf_counter()
    sc = load_scenario(os.path.join(CONFIG_DIR, spec.config), spec.overrides())
    r = simulate(sc, duration=duration)
    c = sc.controller
    m = run_metrics(r, c["metrics.steady_start"], c["metrics.jitter_window"]).as_dict()
    steady = steady_window(r.t, c["metrics.steady_start"])
    m["network_f_rms_nm"] = [float(np.sqrt(np.mean(r.f_true[steady, j] ** 2))) for j in range(len(r.joints))]
    d = Decimated(r.scenario, r.controller, r.joints, r.dt, r.t[::every], r.tau_min, r.tau_max, r.duration,
                  {k: getattr(r, k)[::every] for k in SERIES})
    return spec.key, m, d, time.perf_counter() - t0


@dataclass(frozen=True)
class PaperFigure:
    """One of the report's figures: the runs it shows and how it is drawn (a ``paper.plotting`` function)."""
    stem: str                 # file name without the extension
    heading: str              # its heading in report.md
    title: str                # the figure's own title
    keys: Tuple[str, ...]     # the runs it shows (RunSpec keys), in legend order
    labels: Tuple[str, ...]   # their legend labels
    plot: str = "plot_compare"


def _label(key: str) -> str:
    return LABELS.get(key.split("/")[1], key.split("/")[1])


def _compare(stem: str, keys, title: str, labels=None) -> PaperFigure:
    return PaperFigure(stem, title, title, tuple(keys), tuple(labels or [_label(k) for k in keys]))


def paper_figures() -> List[PaperFigure]:
    """The report's figures in report order: Figs 4-11 of Section 5 and the conditions figure."""
    figures = [_compare("fig4_switching_step", [s.key for s in SECTION_5_1],
                        "Fig. 4: unit step, smooth switching vs single gain functions")]
    for sig, num in (("step", 5), ("periodic", 6)):
        figures.append(_compare(f"fig{num}_{sig}_backstepping",
                                [f"{sig}/blf_anbg", f"{sig}/backstepping_big", f"{sig}/backstepping_small"],
                                f"Fig. {num}: {sig}, BLF-ANBG vs fixed-gain backstepping"))
    for sig, num in (("step", 7), ("periodic", 8)):
        figures.append(_compare(f"fig{num}_{sig}_smc_pd", [f"{sig}/blf_anbg", f"{sig}/smc", f"{sig}/pd_gravity"],
                                f"Fig. {num}: {sig}, BLF-ANBG vs SMC and PD"))
    for sig, num in (("step", 10), ("periodic", 11)):
        figures.append(_compare(f"fig{num}_{sig}_table5",
                                [f"{sig}_table5/{c}" for c in ("blf_anbg", "blf_gss", "smc", "pd_gravity")],
                                f"Fig. {num}: {sig} with Table 5 errors and loads"))
    figures.append(PaperFigure("fig9_network", "Fig. 9: network estimate vs true f",
                               "Fig. 9: network estimate vs true f (Table 5)",
                               ("step_table5/blf_anbg", "periodic_table5/blf_anbg"), ("step", "periodic"),
                               "plot_network"))
    figures.append(_compare("conditions_step", ["step/blf_anbg", "step/blf_anbg/unsaturated", "step/blf_anbg/literal"],
                            "Conditions: ±20 N·m (default reading), unsaturated, literal eq. 8",
                            ["±20 N·m", "unsaturated", "literal eq. 8"]))
    return figures


@dataclass(frozen=True)
class FigurePlan:
    """Where and how the report's figures are written (all of them, unless ``figures`` names some)."""
    out_dir: str
    fmt: str = "png"
    dpi: int = 300
    figures: Tuple[PaperFigure, ...] = field(default_factory=lambda: tuple(paper_figures()))

    def file_name(self, figure: PaperFigure) -> str:
        return f"{figure.stem}.{self.fmt}"

    def drawing(self, figure: PaperFigure, series) -> Tuple:
        """The worker's task for ``figure`` (see :func:`_draw`), from the decimated series by key."""
        return (figure.plot, ([series[k] for k in figure.keys], os.path.join(self.out_dir, self.file_name(figure)),
                              figure.title, list(figure.labels)), {"fmt": self.fmt, "dpi": self.dpi})


def run_all(duration: float, jobs: int, progress: bool, specs=None, figures: Optional[FigurePlan] = None):
    """Run ``specs`` (default :func:`all_specs`; anything with ``key``, ``config`` and ``overrides()``) on ``jobs``
    processes: (specs, metrics, series, walls), each dict by key.

    ``figures``: also draw that plan's figures on the same processes, each as soon as the runs it shows are done,
    ahead of the runs still waiting.  Drawing only after every run (a second pool) left a core idle at the end
    of the runs and again at the end of the figures (nine figures of ~1.2 s on two cores)."""
    specs = all_specs() if specs is None else list(specs)
    waiting = list(figures.figures) if figures is not None else []
    keys = {s.key for s in specs}
    for f in waiting:
        missing = [k for k in f.keys if k not in keys]
        if missing:
            raise ValueError(f"figures: {f.stem} shows {missing[0]}, rule: every run a figure shows must be run")
    metrics: Dict[str, Dict] = {}
    series: Dict[str, Decimated] = {}
    walls: Dict[str, float] = {}
    show = progress and sys.stderr.isatty()
    total, done = len(specs) + len(waiting), 0

    def finished(label):
        nonlocal done
        done += 1
        if show:
            sys.stderr.write(f"\r[{done}/{total}] {label:<45}")
            sys.stderr.flush()

    def took(key, m, d, w) -> List[PaperFigure]:
        """Keep one run's results; the figures whose runs are now all done."""
        metrics[key], series[key], walls[key] = m, d, w
        finished(key)
        ready = [f for f in waiting if all(k in series for k in f.keys)]
        for f in ready:
            waiting.remove(f)
        return ready

    if jobs <= 1:
        for s in specs:
            for f in took(*run_spec(s, duration)):
                _draw(figures.drawing(f, series))
                finished(f.stem)
    else:
        todo, draws, running = list(specs), [], {}
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            def submit():
                # one task queued behind each worker's, so no worker waits for the parent; a ready figure first
                while len(running) < jobs + 1 and (draws or todo):
                    if draws:
                        f = draws.pop(0)
                        running[pool.submit(_draw, figures.drawing(f, series))] = f
                    else:
                        s = todo.pop(0)
                        running[pool.submit(run_spec, s, duration)] = s
            submit()
            while running:
                complete, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in complete:
                    task = running.pop(fut)
                    result = fut.result()
                    if isinstance(task, PaperFigure):
                        finished(task.stem)
                    else:
                        draws += took(*result)
                submit()
    if show:
        sys.stderr.write("\r" + " " * 60 + "\r")
    return specs, metrics, series, walls


# ---------------------------------------------------------------- report

def _fmt(v, digits=4):
    if v is None:
        return "n/a"
    if v == 0:
        return "0"
    if abs(v) < 1e-3:
        return f"{v:.1e}"
    return f"{v:.{digits}f}"


def _joint(m, j):
    return m["joints"][j - 1]


def _table(title, paper, key_of, controllers, rows, metrics):
    head = ["Signal", "Joint", "Description"] + [LABELS[c] for c in controllers]
    out = [f"### {title}", "", "Each cell: **ours** (paper).", "", "| " + " | ".join(head) + " |",
           "|" + "---|" * len(head)]
    for (sig, j), cells in paper.items():
        for i, (desc, field_name, prefix) in enumerate(rows):
            line = [sig if i == 0 and j == 1 else "", f"joint {j}" if i == 0 else "", desc]
            for c in controllers:
                ours = _joint(metrics[key_of(sig, c)], j)[field_name]
                theirs = cells[c][i]
                line.append(f"**{prefix}{_fmt(ours)}** ({prefix}{_fmt(theirs)})")
            out.append("| " + " | ".join(line) + " |")
    return out + [""]


ROWS_3 = [("Rise Times (s)", "rise_time_s", ""), ("Tracking Error (rad)", "error_band_rad", "±"),
          ("Jitter Range (rad)", "jitter_rad", "")]
ROWS_2 = ROWS_3[:2]


def key_52(sig, c):
    return f"{sig}/{c}"


def key_53(sig, c):
    return f"{sig}_table5/{c}"


RISE_RESOLUTION = 1e-3   # s: the paper's tables give rise times to 0.1 ms; differences under 1 ms are noise
BAND_RESOLUTION = 1e-4   # rad: the paper's tables give errors to 1e-4 rad


def never(v: Optional[float]) -> float:
    """A time that did not happen (a rise or settling time of None: the run never got there) as +inf, so that it
    compares as slower than any that did; 0.0 stays 0.0."""
    return math.inf if v is None else v


def compare(ours: float, other: float, resolution: float) -> int:
    """-1 if ours is smaller by more than the resolution, +1 if larger, 0 if indistinguishable."""
    if abs(ours - other) <= resolution or (math.isinf(ours) and math.isinf(other)):
        return 0
    return -1 if ours < other else 1


def verdicts(metrics: Dict[str, Dict]) -> List[Tuple[str, str, str]]:
    """(claim, verdict, evidence) for each claim of Sections 4-5, computed from the runs."""
    out = []

    def j(key, n, field_name):
        return _joint(metrics[key], n)[field_name]

    def worst(key, field_name, fn=max):
        return fn(jm[field_name] if jm[field_name] is not None else math.inf for jm in metrics[key]["joints"])

    # 1. Section 5.1
    sw, er, ra = "step/blf_anbg", "step/blf_error_gain", "step/blf_rate_gain"
    def rise(key, n):
        return never(j(key, n, "rise_time_s"))
    fast = all(rise(sw, n) <= 1.05 * rise(er, n) for n in (1, 2))
    steady = all(j(sw, n, "jitter_rad") <= 2 * j(ra, n, "jitter_rad") + 1e-9
                 and j(sw, n, "overshoot_rad") <= 1.5 * j(ra, n, "overshoot_rad") + 0.01 for n in (1, 2))
    verdict = "holds" if fast and steady else ("holds only in part" if fast or steady else "does not hold")
    out.append(("5.1: smooth switching (eq. 21) is as fast as the error gain (eq. 18) and as steady as the rate "
                "gain (eq. 19)", verdict,
                f"joint 1, switching / error / rate: rise s {_fmt(j(sw, 1, 'rise_time_s'))} / "
                f"{_fmt(j(er, 1, 'rise_time_s'))} / {_fmt(j(ra, 1, 'rise_time_s'))}; overshoot rad "
                f"{_fmt(j(sw, 1, 'overshoot_rad'))} / {_fmt(j(er, 1, 'overshoot_rad'))} / "
                f"{_fmt(j(ra, 1, 'overshoot_rad'))}; jitter rad {_fmt(j(sw, 1, 'jitter_rad'))} / "
                f"{_fmt(j(er, 1, 'jitter_rad'))} / {_fmt(j(ra, 1, 'jitter_rad'))}. Criteria, both joints: rise "
                "within 5 % of the error gain's; overshoot within 1.5x (+0.01 rad) and jitter within 2x of the rate "
                "gain's. " + ("Fast: yes. " if fast else "Fast: no. ") + ("Steady: yes." if steady else
                "Steady: no, the switching run overshoots like the error gain: saturated, the large error keeps "
                "f(e) near 1 until the arm is already at speed.")))
    # 2. Table 3: resolves the big/small gain contradiction
    rows, ok = [], True
    for sig in ("step", "periodic"):
        b, big, small = f"{sig}/blf_anbg", f"{sig}/backstepping_big", f"{sig}/backstepping_small"
        for n in (1, 2):
            sb, ss = never(j(b, n, "settling_time_s")), never(j(small, n, "settling_time_s"))
            jb, jg = j(b, n, "jitter_rad"), j(big, n, "jitter_rad")
            good = compare(sb, ss, RISE_RESOLUTION) < 0 and compare(jb, jg, BAND_RESOLUTION) <= 0
            ok &= good
            rows.append(f"{sig} j{n}: settles at {_fmt(sb)} s vs small gain {_fmt(ss)} s, jitter {_fmt(jb)} vs big "
                        f"gain {_fmt(jg)} rad, overshoot {_fmt(j(b, n, 'overshoot_rad'))} vs small gain "
                        f"{_fmt(j(small, n, 'overshoot_rad'))} rad")
    out.append(("Table 3: BLF-ANBG reaches steady state sooner than small-gain and with less jitter than big-gain "
                "backstepping", "holds" if ok else "does not hold",
                "settling time is the last instant |e| > 2 % of |e(0)| (n/a: still outside at the run's end): "
                + "; ".join(rows) + "."))
    # 3. Table 4: compared at the paper's own precision (rise times to 1 ms, errors to 1e-4 rad)
    faster, tighter, level, worse = [], [], [], []
    for sig in ("step", "periodic"):
        b = f"{sig}/blf_anbg"
        for other in ("smc", "pd_gravity"):
            o = f"{sig}/{other}"
            for n in (1, 2):
                tag = f"{sig} j{n} vs {LABELS[other]}"
                rb, ro = never(j(b, n, "rise_time_s")), never(j(o, n, "rise_time_s"))
                (faster if compare(rb, ro, RISE_RESOLUTION) < 0 else worse).append(
                    f"{tag}: rise {_fmt(rb)} vs {_fmt(ro)} s")
                bb, bo = j(b, n, "error_band_rad"), j(o, n, "error_band_rad")
                c = compare(bb, bo, BAND_RESOLUTION)
                (tighter if c < 0 else level if c == 0 else worse).append(
                    f"{tag}: band ±{_fmt(bb)} vs ±{_fmt(bo)} rad")
    v = "holds" if len(faster) == 8 and len(tighter) == 8 else ("holds only in part" if faster or tighter
                                                                 else "does not hold")
    out.append(("Table 4: BLF-ANBG rises faster and tracks tighter than SMC and PD", v,
                f"faster in {len(faster)} of 8 comparisons, tighter in {len(tighter)} of 8, indistinguishable at "
                f"{BAND_RESOLUTION:g} rad in {len(level)}"
                + (": " + "; ".join(level) if level else "") + (". Worse: " + "; ".join(worse) if worse else "")
                + "."))
    # 4. Table 6: the network helps under Table 5
    better, rows = 0, []
    for sig in ("step", "periodic"):
        a, g = f"{sig}_table5/blf_anbg", f"{sig}_table5/blf_gss"
        for n in (1, 2):
            ba, bg = j(a, n, "error_band_rad"), j(g, n, "error_band_rad")
            better += compare(ba, bg, BAND_RESOLUTION) < 0
            rows.append(f"{sig} j{n}: ±{_fmt(ba)} vs ±{_fmt(bg)}")
    out.append(("Table 6: with Table 5 errors and loads the network makes BLF-ANBG track tighter than BLF-GSS",
                "holds" if better == 4 else ("holds only in part" if better else "does not hold"),
                f"tighter at the paper's {BAND_RESOLUTION:g} rad precision in {better} of 4; steady band BLF-ANBG vs "
                "BLF-GSS: " + "; ".join(rows) + "."))
    # 5. Fig. 9
    rows, ok = [], True
    for sig in ("step", "periodic"):
        a = f"{sig}_table5/blf_anbg"
        for n in (1, 2):
            err = j(a, n, "network_error_rms_nm")
            ref = metrics[a]["network_f_rms_nm"][n - 1]
            ok &= err <= 0.2 * ref
            rows.append(f"{sig} j{n}: RMS(f - f_hat) {_fmt(err)} N*m vs RMS(f) {_fmt(ref)} N*m")
    out.append(("Fig. 9: the network approximates the modelling error and load within 2 s",
                "holds" if ok else "does not hold",
                "steady window t >= 2 s; criterion RMS error <= 20 % of RMS f: " + "; ".join(rows) + "."))
    # 6. Section 4.2: constraints
    sat_keys = [k for k in ("step/blf_anbg", "periodic/blf_anbg", "step_table5/blf_anbg", "periodic_table5/blf_anbg")]
    viol = [k for k in sat_keys if metrics[k]["constraint_violated"]]
    unsat = ["step/blf_anbg/unsaturated", "periodic/blf_anbg/unsaturated"]
    unsat_ok = all(not metrics[k]["constraint_violated"] for k in unsat)
    peak = max(worst(k, "peak_torque_nm") for k in unsat)
    if not viol:
        v = "holds"
    elif unsat_ok:
        v = "holds only under stated conditions"
    else:
        v = "does not hold"
    out.append(("Section 4.2: the joint outputs never leave [y_min(t), y_max(t)]", v,
                (f"with ±20 N*m BLF-ANBG violates the constraints in {len(viol)} of 4 scenarios "
                 f"(worst margin {_fmt(min(worst(k, 'min_margin_rad', min) for k in sat_keys))} rad): the barrier "
                 f"term cannot act while eq. 9 clips the torque, and the proof of Section 4 ignores tau_n. "
                 if viol else "all margins positive. ")
                + (f"Unsaturated (limits ±1e6 N*m) it holds in step and periodic runs, at a peak torque of "
                   f"{peak:.3g} N*m." if unsat_ok else "It fails even unsaturated.")))
    # 7. The drive model
    lit = "step/blf_anbg/literal"
    out.append(("Eq. 8 as printed (C_bar = mu C + R_m / mu, mu = 0.01) describes an arm that can follow the step",
                "does not hold" if (j(lit, 1, "rise_time_s") is None) else "holds",
                f"literal reading: rise time {_fmt(j(lit, 1, 'rise_time_s'))}, final error joint 1 "
                f"{_fmt(j(lit, 1, 'error_band_rad'))} rad: 600 N*m*s/rad of damping caps the speed at 20/600 rad/s."))
    # 8. Numbers
    diffs = []
    for (sig, n), cells in PAPER_TABLE_3.items():
        ours = j(f"{sig}/blf_anbg", n, "rise_time_s")
        diffs.append((ours, cells["blf_anbg"][0]))
    close = sum(1 for o, p in diffs if o is not None and abs(o - p) <= 0.2 * p)
    out.append(("The tables' numbers (rise times, ± error bands, jitter) reproduce",
                "does not hold",
                f"{close} of {len(diffs)} BLF-ANBG rise times are within 20 % of the paper's; our steady error bands "
                "are orders of magnitude smaller than the paper's (a noise-free fixed-step simulation has no "
                "measurement noise to track); the rankings are judged claim by claim above. The paper gives no SMC/PD "
                "gains, no a, no RBF centres or widths, and no definition of rise time or jitter; ours are in the README."))
    return out


def _draw(drawing: Tuple) -> str:
    """Worker: one figure, ``(paper.plotting function name, args, kwargs)``."""
    from blfanbg_ros.paper import plotting
    name, args, kwargs = drawing
    return getattr(plotting, name)(*args, **kwargs)


def write_report(out_dir: str, duration: float, metrics, series, walls, wall_total: float, jobs: int,
                 fmt: str = "png", dpi: int = 300, sensitivity=None, noise=None, montecarlo=None) -> str:
    """report.md and results.json in ``out_dir``, naming the figures (``fmt``: png at ``dpi``, or pdf) that
    :func:`run_all` drew there with ``figures=FigurePlan(out_dir, fmt, dpi)``; ``wall_total`` is that call's wall.

    ``sensitivity`` (a ``paper.sensitivity.Sensitivity``, or None): its section follows the verdicts, and
    each headline verdict gets a sentence naming the reading it rests on; without it the report is as before.
    ``noise`` (a ``paper.noise_study.NoiseStudy``, or None): the sensor-noise section and its figure follow.
    ``montecarlo`` (a ``study.summary.Summary``, or None): the Monte Carlo robustness section and its figure.
    """
    os.makedirs(out_dir, exist_ok=True)
    plan = FigurePlan(out_dir, fmt, dpi)
    figs = [(plan.file_name(f), f.heading) for f in plan.figures]

    lines = ["# BLF-ANBG, Section 5 rerun", "",
             f"blfanbg_ros {__version__}; {duration:g} s per run at dt = 1e-4 s, RK4, zero-order-hold torque; "
             f"{len(metrics)} runs on {jobs} process(es) in {wall_total:.1f} s wall with their figures.", "",
             "**Reading used** (README, *Paper notes*): mu = 0.01 (Table 1's eta); M_bar = mu M + J_m/mu; "
             f"{READING_TEXT[configs_reading()]} (`drive.reading: {configs_reading()}`; the literal mu C + R_m/mu is "
             "run below and fails); Delta_G = 0.2 G(q); eq. 19 with xi the magnification and zeta the scale; "
             "f of eq. 11 carries -tau_n; sgn smoothed by tanh(dq/1e-3); rise time 10-90 % of the initial error; "
             "steady window t >= 2 s; torque limits ±20 N*m.", "",
             "## Verdicts", ""]
    for i, (claim, verdict, evidence) in enumerate(verdicts(metrics)):
        note = ""
        if sensitivity is not None:
            from blfanbg_ros.paper.sensitivity import headline_note
            note = " " + headline_note(sensitivity, i)
        lines += [f"- **{claim}: {verdict}.** {evidence}{note}"]
    lines += [""]
    if sensitivity is not None:
        from blfanbg_ros.paper.sensitivity import markdown
        lines += markdown(sensitivity)
        lines += [""]
    if noise is not None:
        from blfanbg_ros.paper.noise_study import write_section
        lines += write_section(noise, out_dir, fmt, dpi)
    if montecarlo is not None:
        from blfanbg_ros.study.summary import markdown as montecarlo_markdown, plot_summary
        name = f"montecarlo.{fmt}"
        plot_summary(montecarlo, os.path.join(out_dir, name), LABELS, dpi=dpi)
        results = os.path.abspath(montecarlo.results)
        own = os.path.dirname(results) == os.path.abspath(out_dir)   # the report's own draws (paper.montecarlo)
        where = f"`{os.path.basename(results)}/` beside this report" if own else f"`{montecarlo.results}`"
        scope = (f"the first {montecarlo.points // max(1, len(montecarlo.controllers))} draws of "
                 "config/sweeps/montecarlo_table5.yaml, the same points as the full study's first; the full "
                 "1,000 draws: `blfanbg sweep` the spec and `blfanbg paper --montecarlo RESULTS`" if own
                 else "config/sweeps/montecarlo_table5.yaml")
        lines += ["## Monte Carlo robustness", "",
                  f"Table 5's error scales and load amplitude drawn at random ({montecarlo.points} points in "
                  f"{where}; {scope}; docs/montecarlo.md). Per controller, the worst joint of each point:", ""]
        lines += montecarlo_markdown(montecarlo, LABELS)
        draws = montecarlo.points // max(1, len(montecarlo.controllers))
        if draws < 200:  # the tails of a small sample: say what it can carry
            tail = max(1, round(0.05 * draws))
            lines += ["", f"*{draws} draws: the 5 % and 95 % quantiles rest on about {tail} draw(s) each, so read the "
                      "paired count and the median; the tails need the full 1,000 draws (`--montecarlo RESULTS`).*"]
        lines += ["", f"![Monte Carlo robustness]({name})", ""]
    lines += ["## Tables", ""]
    lines += _table("Table 3: rise time and error range vs traditional backstepping", PAPER_TABLE_3, key_52,
                    ["blf_anbg", "backstepping_big", "backstepping_small"], ROWS_3, metrics)
    lines += _table("Table 4: rise time and error range without modelling error and load", PAPER_TABLE_4, key_52,
                    ["blf_anbg", "smc", "pd_gravity"], ROWS_2, metrics)
    lines += _table("Table 6: tracking with modelling error and load", PAPER_TABLE_6, key_53,
                    ["blf_anbg", "blf_gss", "smc", "pd_gravity"], ROWS_2, metrics)
    lines += ["### Every run", "",
              "| run | joint | rise s | settle s | band ±rad | jitter rad | overshoot rad | min margin rad | "
              "sat. fraction | peak N*m | RMS(f - f_hat) N*m | wall s |", "|" + "---|" * 12]
    for key in sorted(metrics):
        for jm in metrics[key]["joints"]:
            lines.append(f"| {key} | {jm['name']} | {_fmt(jm['rise_time_s'])} | {_fmt(jm['settling_time_s'])} | "
                         f"{_fmt(jm['error_band_rad'])} | "
                         f"{_fmt(jm['jitter_rad'])} | {_fmt(jm['overshoot_rad'])} | {jm['min_margin_rad']:+.4f} | "
                         f"{jm['saturated_fraction']:.3f} | {jm['peak_torque_nm']:.3g} | "
                         f"{jm['network_error_rms_nm']:.3g} | {walls[key]:.1f} |")
    lines += ["", "## Figures", ""]
    for name, title in figs:
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    path = os.path.join(out_dir, "report.md")
    with open(path, "w", encoding="utf-8") as stream:
        stream.write("\n".join(lines))
    doc = {"version": __version__, "duration_s": duration, "wall_s": wall_total, "jobs": jobs,
           "runs": metrics, "verdicts": [{"claim": c, "verdict": v, "evidence": e} for c, v, e in verdicts(metrics)]}
    if sensitivity is not None:
        from blfanbg_ros.paper.sensitivity import as_json
        doc["sensitivity"] = as_json(sensitivity)
    if noise is not None:
        from blfanbg_ros.paper import noise_study
        doc["noise"] = noise_study.as_json(noise)
    if montecarlo is not None:
        from blfanbg_ros.study.summary import QUANTILES

        def number(v):
            return float(v) if math.isfinite(v) else None
        doc["montecarlo"] = {
            "results": montecarlo.results, "points": montecarlo.points, "controllers": list(montecarlo.controllers),
            "reading": list(montecarlo.reading), "quantiles_at": list(QUANTILES), "answer": montecarlo.answer(),
            "paired": None if montecarlo.paired is None else {
                "pairs": montecarlo.paired.pairs, "anbg_smaller": montecarlo.paired.anbg_smaller,
                "median_ratio": number(montecarlo.paired.median_ratio)},
            "distributions": [{"controller": d.controller, "metric": d.metric, "measured": int(len(d.values)),
                               "failed": d.failed, "quantiles": [number(q) for q in d.quantiles],
                               "mean": number(d.mean), "kept_fraction": number(d.kept_fraction)}
                              for d in montecarlo.dists.values()]}
    with open(os.path.join(out_dir, "results.json"), "w", encoding="utf-8") as stream:
        json.dump(doc, stream, indent=2)
    return path
