"""Table 3's jitter comparison with a real sensor (issue 11, item 3), for ``blfanbg paper``.

The paper reports steady-state jitter for big-gain backstepping (0.032 rad) that a noise-free fixed-step
simulation cannot show.  Here the unit step of Table 3 (config/step.yaml: BLF-ANBG, big-gain and
small-gain backstepping) is run again with the controller fed through the sensor stage
(``blfanbg_ros/core/sensor.py``): an encoder on the motor shaft, read through the gear (joint step
2 pi mu / N), and the velocity estimated by differencing the quantised angles, as a drive without a
tachometer does.  No noise is added beyond the encoder's own quantisation, and nothing is tuned.

Both feasible drive readings are run, each pinned explicitly (``drive.reading`` in both blocks), because
BLF-ANBG's transient, and with it what the steady window holds, depends on the reading:
``joint_side_damping`` (C_bar = mu C + mu R_m, 0.06 N*m*s/rad) and ``rm_joint_side`` (C_bar = mu C + R_m,
6 N*m*s/rad).  The jitter is the report's (``core.metrics.jitter``: peak-to-peak of e minus its centred
moving average over the steady window) on the arm's true angle, not on the quantised reading.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

from blfanbg_ros.paper import report

READINGS = ("joint_side_damping", "rm_joint_side")
CONTROLLERS = (("blf_anbg", ""), ("backstepping", "big"), ("backstepping", "small"))
CONFIG = "step.yaml"
MAX_DURATION = 4.0  # s per run: 2 s of steady window after Table 3's t >= 2 s, enough to see a sustained jitter


@dataclass(frozen=True)
class Encoder:
    name: str
    counts: float       # per motor revolution; 0: the exact angle
    velocity: str       # sensor.velocity

    def sim_overrides(self) -> Dict:
        return {"sensor.encoder_counts": [float(self.counts)], "sensor.velocity": self.velocity}


NOISE_FREE = Encoder("noise-free", 0.0, "exact")
ENCODERS = (NOISE_FREE,
            Encoder("2^17-count absolute encoder, differenced velocity", 2.0 ** 17, "differenced"),
            Encoder("4096-count encoder (1024 lines x 4), differenced velocity", 4096.0, "differenced"))


@dataclass(frozen=True)
class NoiseRun:
    """One run, in the shape ``report.run_spec`` takes (key, config, overrides())."""
    reading: str
    encoder: Encoder
    controller: str
    preset: str = ""
    config: str = CONFIG

    @property
    def label(self) -> str:
        return self.controller + (f"_{self.preset}" if self.preset else "")

    @property
    def key(self) -> str:
        return f"noise/{self.reading}/{self.encoder.counts:g}/{self.label}"

    def overrides(self) -> Dict[str, Dict]:
        both = {"drive.reading": self.reading}  # pinned: the verdict depends on the reading
        ctl = dict(both, **{"controller.type": self.controller})
        if self.preset:
            ctl["backstepping.preset"] = self.preset
        return {"sim": dict(both, **self.encoder.sim_overrides()), "controller": ctl}


def noise_runs(encoders: Sequence[Encoder] = ENCODERS, readings: Sequence[str] = READINGS) -> List[NoiseRun]:
    return [NoiseRun(r, e, c, p) for r in readings for e in encoders for c, p in CONTROLLERS]


@dataclass
class NoiseStudy:
    duration: float
    runs: List[NoiseRun]
    metrics: Dict[str, Dict]
    wall: float

    def jitter(self, reading: str, encoder: Encoder, label: str, joint: int) -> float:
        """Jitter (rad) of joint ``joint`` (1-based) in that run."""
        return self.metrics[f"noise/{reading}/{encoder.counts:g}/{label}"]["joints"][joint - 1]["jitter_rad"]


def run_noise_study(duration: float, jobs: int, progress: bool = False) -> NoiseStudy:
    """Every run of :func:`noise_runs` for ``duration`` s (at most MAX_DURATION) on ``jobs`` processes."""
    t0 = time.perf_counter()
    duration = min(duration, MAX_DURATION)
    runs = noise_runs()
    _, metrics, _, _ = report.run_all(duration, jobs, progress, specs=runs)
    return NoiseStudy(duration, runs, metrics, time.perf_counter() - t0)


def claim_appears(study: NoiseStudy, reading: str, encoder: Encoder) -> Tuple[bool, str]:
    """Does "big gain causes jitter, BLF-ANBG does not" show: on every joint, big-gain backstepping's jitter
    exceeds BLF-ANBG's by more than the paper's 1e-4 rad precision (report.compare)?  With the evidence."""
    rows, ok = [], True
    for n in (1, 2):
        jb = study.jitter(reading, encoder, "blf_anbg", n)
        jg = study.jitter(reading, encoder, "backstepping_big", n)
        js = study.jitter(reading, encoder, "backstepping_small", n)
        ok &= report.compare(jg, jb, report.BAND_RESOLUTION) > 0
        rows.append(f"j{n}: big {report._fmt(jg)}, BLF-ANBG {report._fmt(jb)}, small {report._fmt(js)} rad")
    return ok, "; ".join(rows)


def markdown(study: NoiseStudy, figure: str) -> List[str]:
    lines = ["## Sensor noise and quantisation: Table 3's jitter", "",
             f"config/step.yaml (unit step, ±20 N·m), {study.duration:g} s per run, {len(study.runs)} runs in "
             f"{study.wall:.1f} s wall (`blfanbg_ros/paper/noise_study.py`). The controller sees the state through "
             "the sensor stage (`sensor.*` parameters, `blfanbg_ros/core/sensor.py`): an encoder of N counts per "
             "motor revolution read through the gear, joint step 2π·μ/N (μ = 0.01: 4.79e-7 rad for N = 2^17, "
             "1.53e-5 rad for N = 4096), and the velocity as the backward difference of the quantised angles "
             "over dt = 1e-4 s (velocity steps of 4.79e-3 and 0.153 rad/s). No further noise, nothing tuned. "
             "Jitter as in Table 3 (peak-to-peak of e minus its 50 ms centred moving average, t >= 2 s) on the "
             f"arm's true angle; runs are at most {MAX_DURATION:g} s, so the steady window is shorter than the "
             "tables' and the noise-free rows may differ from them slightly. Each drive reading is pinned in both "
             "nodes' parameters: the verdict depends on it.", "",
             "The paper's claim (Table 3, Section 5.2): big-gain backstepping jitters in steady state (0.032 / "
             "0.0035 rad), BLF-ANBG does not (0.0005 rad). *Appears* = on both joints big-gain jitter exceeds "
             "BLF-ANBG's by more than the paper's 1e-4 rad precision.", "",
             "| reading | sensor | appears | jitter rad (big / BLF-ANBG / small) |", "|---|---|---|---|"]
    for reading in READINGS:
        for enc in ENCODERS:
            ok, evidence = claim_appears(study, reading, enc)
            lines.append(f"| {reading} | {enc.name} | {'yes' if ok else 'no'} | {evidence} |")
    lines += [""] + [f"- {line}" for line in summary(study)]
    lines += ["", f"![Table 3 jitter, noise-free vs encoder]({figure})", ""]
    return lines


def summary(study: NoiseStudy) -> List[str]:
    """One sentence per reading: where the claim appears, and whether the sensor is what makes it appear."""
    out = []
    for reading in READINGS:
        seen = {enc.name: claim_appears(study, reading, enc)[0] for enc in ENCODERS}
        with_sensor = [name for name, ok in seen.items() if ok and name != NOISE_FREE.name]
        if seen[NOISE_FREE.name]:
            cause = ("it appears without any sensor effect, so the jitter is the loop's own (not the encoder's)"
                     + ("" if len(with_sensor) == len(ENCODERS) - 1 else ", and an encoder removes it"))
        elif with_sensor:
            cause = "the encoder makes it appear (" + "; ".join(with_sensor) + ")"
        else:
            cause = "it appears neither noise-free nor with any encoder run here"
        out.append(f"**{reading}**: {cause}.")
    return out


def as_json(study: NoiseStudy) -> Dict:
    out = {"duration_s": study.duration, "wall_s": study.wall, "summary": summary(study), "rows": []}
    for reading in READINGS:
        for enc in ENCODERS:
            ok, evidence = claim_appears(study, reading, enc)
            out["rows"].append({"reading": reading, "sensor": enc.name, "encoder_counts": enc.counts,
                                "velocity": enc.velocity, "claim_appears": ok, "evidence": evidence,
                                "jitter_rad": {label: [study.jitter(reading, enc, label, n) for n in (1, 2)]
                                               for label in (c + (f"_{p}" if p else "") for c, p in CONTROLLERS)}})
    return out


def plot_jitter(study: NoiseStudy, path: str, fmt: str = "png", dpi: int = 300) -> str:
    """One panel per reading x joint: jitter per controller (log axis), a bar per sensor."""
    from blfanbg_ros.paper import plotting as pl

    @pl.paper_style
    def build():
        fig, axes = pl.new_figure(len(READINGS), 2)
        labels = [c + (f"_{p}" if p else "") for c, p in CONTROLLERS]
        width = 0.8 / len(ENCODERS)
        floor = 1e-9  # rad: a noise-free jitter below this is drawn at it (the axis is logarithmic)
        for r, reading in enumerate(READINGS):
            for j in (1, 2):
                ax = axes[r][j - 1]
                for e, enc in enumerate(ENCODERS):
                    vals = [max(study.jitter(reading, enc, lab, j), floor) for lab in labels]
                    xs = [i + (e - (len(ENCODERS) - 1) / 2) * width for i in range(len(labels))]
                    ax.bar(xs, vals, width, color=pl.COLORS[e], label=enc.name.split(",")[0], zorder=3,
                           edgecolor="black", linewidth=0.4)
                ax.set_yscale("log")
                ax.set_xticks(range(len(labels)))
                ax.set_xticklabels([report.LABELS[lab] for lab in labels])
                ax.set_title(f"{reading}, joint {j}")
                ax.axhline(report.BAND_RESOLUTION, label="the paper's 1e-4 rad precision", **pl.BOUND)
                if j == 1:
                    ax.set_ylabel(f"jitter (rad, floor {floor:g})")
                ax.grid(axis="x", visible=False)
        pl._legend(fig, [axes[0][0]], first=[enc.name.split(",")[0] for enc in ENCODERS], ncol=2)
        fig.suptitle("Table 3 jitter, unit step: noise-free vs motor encoder (differenced velocity)")
        return fig

    return pl.save(build(), path, fmt, dpi)


def write_section(study: NoiseStudy, out_dir: str, fmt: str = "png", dpi: int = 300) -> List[str]:
    """The figure into ``out_dir`` and the report's markdown lines."""
    name = f"noise_jitter.{fmt}"
    plot_jitter(study, os.path.join(out_dir, name), fmt, dpi)
    return markdown(study, name)

