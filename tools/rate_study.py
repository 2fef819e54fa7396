"""The rate study of docs/rate_study.md: the paper's gains at dt = 1e-4 .. 2e-3 s, and the plant's own RK4 error.

``python tools/rate_study.py [--reading NAME]`` prints the Markdown tables of docs/rate_study.md (about a
minute once the kernel is compiled), under the configs' own drive reading or, with ``--reading``, under NAME
(``drive.reading`` for both nodes; section 1 of the page was measured under ``joint_side_damping``);
``--plot-commands`` prints the commands that draw its figures from the sweep.  "stable" is decided from the run alone, never from a target: every sample finite, and
over the steady window (t >= metrics.steady_start) the applied torque changes from one period to the next by
less than 1 % of the torque limit (:func:`chatter`).  The sampled loop's unstable mode has a real eigenvalue
below -1 (it flips sign every period), so it shows as period-to-period torque chatter; eq. 19's rate gain
then falls and the saturation clips, which holds it in a limit cycle instead of letting it diverge.
"""

import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from blfanbg_ros.core import plant as P  # noqa: E402
from blfanbg_ros.core.metrics import run_metrics, steady_window  # noqa: E402
from blfanbg_ros.core.simulation import load_scenario, simulate  # noqa: E402

DTS = (1e-4, 5e-4, 1e-3, 2e-3)
CONTROLLERS = (("blf_anbg", None), ("blf_gss", None), ("backstepping", "big"), ("backstepping", "small"),
               ("smc", None), ("pd_gravity", None))
DURATION = 5.0
CHATTER_LIMIT = 0.01  # of the torque limit
READING = {}  # --reading NAME: {"drive.reading": NAME} for both nodes; empty = each config's own reading


def chatter(r, steady):
    """max over the joints of max_k |tau_sat[k+1] - tau_sat[k]| in the steady window, / the torque limit."""
    d = np.abs(np.diff(r.tau_sat[steady], axis=0)).max(axis=0)
    return float(np.max(d / np.maximum(np.abs(r.tau_max), np.abs(r.tau_min))))


def scenario(config, dt, preset=None):
    ctrl = {"dt": dt, **READING}
    if preset:
        ctrl["backstepping.preset"] = preset
    return load_scenario(os.path.join(ROOT, "config", config), {"sim": {"dt": dt, **READING}, "controller": ctrl})


def measure(config, dt, controller, preset):
    sc = scenario(config, dt, preset)
    r = simulate(sc, controller, duration=DURATION)
    finite = bool(np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau_sat)))
    m = run_metrics(r, sc.controller["metrics.steady_start"], sc.controller["metrics.jitter_window"])
    steady = steady_window(r.t, sc.controller["metrics.steady_start"])
    sat = (r.tau[steady] >= r.tau_max) | (r.tau[steady] <= r.tau_min)
    jit = max(j.jitter_rad for j in m.joints)
    ch = chatter(r, steady)
    stable = finite and ch < CHATTER_LIMIT
    rise = [j.rise_time_s for j in m.joints]
    return {"config": config, "dt": dt, "controller": r.controller, "stable": stable, "finite": finite,
            "kept": not m.constraint_violated, "rise": None if any(v is None for v in rise) else max(rise),
            "overshoot": max(j.overshoot_rad for j in m.joints), "band": max(j.error_band_rad for j in m.joints),
            "jitter": jit, "chatter": ch, "steady_sat": float(np.mean(sat)), "margin": min(j.min_margin_rad for j in m.joints)}


def fmt(v, spec):
    return "—" if v is None else format(v, spec)


def integrator_check(config="step.yaml", dt=2e-3, sub=10):
    """The plant alone under the torques a closed-loop run at dt applied: one RK4 step of dt against sub steps
    of dt/sub with the same held torque, from every recorded state; and the open-loop drift over the run."""
    sc = scenario(config, dt)
    r = simulate(sc, "blf_anbg", duration=2.0)
    x = np.concatenate([r.q, r.dq], axis=1)
    n = r.q.shape[1]
    local_q, local_dq, step_dq = 0.0, 0.0, 0.0
    xa, xb = x[0].copy(), x[0].copy()
    for k in range(len(r.t) - 1):
        u, t = r.tau_sat[k].copy(), float(r.t[k])
        coarse, _ = P.rk4_step(sc.plant, t, x[k], u, dt)
        fine = x[k].copy()
        for s in range(sub):
            fine, _ = P.rk4_step(sc.plant, t + s * dt / sub, fine, u, dt / sub)
        local_q = max(local_q, float(np.max(np.abs(coarse[:n] - fine[:n]))))
        local_dq = max(local_dq, float(np.max(np.abs(coarse[n:] - fine[n:]))))
        step_dq = max(step_dq, float(np.max(np.abs(fine[n:] - x[k, n:]))))
        xa, _ = P.rk4_step(sc.plant, t, xa, u, dt)          # open loop, same torque sequence
        for s in range(sub):
            xb, _ = P.rk4_step(sc.plant, t + s * dt / sub, xb, u, dt / sub)
    drift = np.abs(xa - xb)
    return {"dt": dt, "local_q": local_q, "local_dq": local_dq, "step_dq": step_dq,
            "drift_q": float(np.max(drift[:n])), "drift_dq": float(np.max(drift[n:])), "steps": len(r.t)}


def fine_plant_loop(config, dt, controller, preset=None, sub=10, duration=DURATION):
    """The same closed loop with the plant integrated by ``sub`` RK4 steps of dt/sub per held period (the
    controller still samples at dt, the torque still held over dt): the steady-window fraction of commands at
    the limit and the chatter, as in :func:`measure`.  If the loop fails here too, the failure is the controller's sampling,
    not the plant's integrator."""
    from blfanbg_ros.core.simulation import ControllerRunner
    sc = scenario(config, dt, preset)
    ctrl = ControllerRunner(sc.controller, controller)
    n = len(sc.joints)
    x = np.concatenate([np.asarray(sc.sim["initial.position"], float), np.asarray(sc.sim["initial.velocity"], float)])
    steps = int(round(duration / dt))
    steady_start = sc.controller["metrics.steady_start"]
    sat, count, ch, prev = 0, 0, 0.0, None
    tmin, tmax = np.asarray(sc.plant.drive.tau_min), np.asarray(sc.plant.drive.tau_max)
    limit = np.maximum(np.abs(tmax), np.abs(tmin))
    for k in range(steps):
        t = k * dt
        _, _, out = ctrl.compute(t, x[:n], x[n:])
        tau = np.asarray(out.diag.tau)
        u = np.clip(np.asarray(out.tau_sat), tmin, tmax)
        for s in range(sub):
            x, _ = P.rk4_step(sc.plant, t + s * dt / sub, x, u, dt / sub)
        if t >= steady_start:
            count += 1
            sat += int(np.any((tau >= tmax) | (tau <= tmin)))
            if prev is not None:
                ch = max(ch, float(np.max(np.abs(u - prev) / limit)))
            prev = u
    return {"dt": dt, "controller": ctrl.controller.name, "steady_sat": sat / max(count, 1), "chatter": ch,
            "finite": bool(np.all(np.isfinite(x)))}


def friction_mode(config):
    """The plant's stiffest velocity mode at rest (1/s) at the start pose: core/plant.py velocity_mode (the
    tanh-smoothed Coulomb friction, friction.coulomb / friction.sign_smoothing over the inertia)."""
    sc = load_scenario(os.path.join(ROOT, "config", config))
    return P.velocity_mode(sc.plant, sc.sim["initial.position"])


def curve(k_sum, c):
    """--curve points of lambda = c / (k_sum dt) over the map's dt range (docs/rate_study.md, section 3)."""
    return ",".join(f"{d:.6g}:{c / (k_sum * d):.6g}" for d in np.geomspace(1e-4, 2.2e-3, 12))


def plot_commands(results="sweep_out/rate_gain"):
    """The two `blfanbg sweep plot` commands that draw docs/rate_study*.png, the predicted limits over them."""
    top, rest = 3275.0 + 1.45, 2270.0 + 1.45  # 1/s: every gain at its top / at rest, plus k_bar (section 2)
    base = f"blfanbg sweep plot {results} --x dt --y gain_scale --metric saturated_fraction"
    return [f"{base} --controller blf_anbg --out docs/rate_study.png --curve 'limit, gains at rest={curve(rest, 2)}' "
            f"--curve 'limit, every gain at max={curve(top, 2)}' --curve 'rule, c = 1={curve(top, 1)}'",
            f"{base} --controller backstepping --out docs/rate_study_backstepping.png "
            f"--curve 'limit (k1 + k2) dt = 2={curve(top, 2)}' --curve 'rule, c = 1={curve(top, 1)}'"]


def main():
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--plot-commands", action="store_true", help="print the commands that draw the figures")
    p.add_argument("--reading", help="drive.reading for both nodes (default: each config's own)")
    args = p.parse_args()
    if args.plot_commands:
        print("\n".join(plot_commands()))
        return
    if args.reading:
        READING["drive.reading"] = args.reading
    rows = [measure(c, dt, name, preset) for c in ("step.yaml", "periodic.yaml") for dt in DTS
            for name, preset in CONTROLLERS]
    print("| config | dt s | controller | stable | constraints kept | rise s | overshoot rad | steady band rad "
          "| steady jitter rad | steady chatter | steady sat frac | min margin rad |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for w in rows:
        print(f"| {w['config'][:-5]} | {w['dt']:g} | {w['controller']} | {'yes' if w['stable'] else '**no**'} | "
              f"{'yes' if w['kept'] else '**no**'} | {fmt(w['rise'], '.4f')} | {w['overshoot']:.4f} | "
              f"{w['band']:.2e} | {w['jitter']:.2e} | {w['chatter']:.3g} | {w['steady_sat']:.3f} | {w['margin']:.4f} |")
    print()
    print("| dt s | steps | one-step max dq change rad/s | one-step RK4 error q rad | dq rad/s "
          "| open-loop drift after 2 s q rad | dq rad/s |")
    print("|---|---|---|---|---|---|---|")
    for dt in DTS[1:]:
        c = integrator_check(dt=dt)
        print(f"| {dt:g} | {c['steps']} | {c['step_dq']:.3e} | {c['local_q']:.2e} | {c['local_dq']:.2e} | "
              f"{c['drift_q']:.2e} | {c['drift_dq']:.2e} |")
    print()
    print("| dt s | controller | steady sat frac, plant RK4 at dt | plant 10 x RK4 at dt/10 |")
    print("|---|---|---|---|")
    for dt in DTS[1:]:
        for name, preset in (("blf_anbg", None), ("backstepping", "big")):
            a = measure("step.yaml", dt, name, preset)
            b = fine_plant_loop("step.yaml", dt, name, preset)
            print(f"| {dt:g} | {a['controller']} | {a['steady_sat']:.3f} | {b['steady_sat']:.3f} |")
    print()
    print("| config | friction mode 1/s | x 1e-4 s | x 1e-3 s | BLF-ANBG at 1 kHz: steady chatter, plant at dt "
          "| plant 20 x RK4 at dt/20 |")
    print("|---|---|---|---|---|---|")
    for config in ("step_1khz.yaml", "ur5_step_1khz.yaml", "panda_periodic_1khz.yaml"):
        lam = friction_mode(config)
        a = fine_plant_loop(config, 1e-3, "blf_anbg", sub=1)
        b = fine_plant_loop(config, 1e-3, "blf_anbg", sub=20)
        print(f"| {config[:-5]} | {lam:.3g} | {lam * 1e-4:.3g} | {lam * 1e-3:.3g} | {a['chatter']:.3g} | "
              f"{b['chatter']:.3g} |")


if __name__ == "__main__":
    from blfanbg_ros.core.schema import ParameterError
    try:
        main()
    except ParameterError as e:  # a bad --reading: one line naming the field and the rule
        sys.exit(f"rate_study: {e}")
