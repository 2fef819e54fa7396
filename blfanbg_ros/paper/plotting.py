"""Paper-style figures (matplotlib, Agg backend; imported only when plotting).

Each figure has one row per joint.  Tracking panels draw q_d dashed, every
controller's q, and the time-varying constraints y_min / y_max as a shaded
band edge, so a violation is visible at a glance; error panels use a symlog
axis because errors span 1 rad at t = 0 to 1e-6 rad in steady state.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

COLORS = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _constraint_band(ax, r, j):
    ax.plot(r.t, r.y_min[:, j], color="0.3", lw=1.0, label="y_min, y_max")
    ax.plot(r.t, r.y_max[:, j], color="0.3", lw=1.0)
    lo, hi = np.min(r.y_min[:, j]), np.max(r.y_max[:, j])
    ax.fill_between(r.t, r.y_max[:, j], hi + 0.5, color="0.85", lw=0)
    ax.fill_between(r.t, lo - 0.5, r.y_min[:, j], color="0.85", lw=0)


def plot_compare(results: Sequence, path: str, title: str, labels: Sequence[str] = None,
                 zoom: float = None) -> str:
    """Tracking with bounds, tracking zoom, error and applied torque, per joint, for several runs."""
    plt = _plt()
    labels = list(labels or [r.controller for r in results])
    ref = results[0]
    n = len(ref.joints)
    zoom = zoom or min(1.0, ref.duration)
    fig, axes = plt.subplots(n, 4, figsize=(17, 3.4 * n), squeeze=False)
    for j, name in enumerate(ref.joints):
        ax_t, ax_z, ax_e, ax_u = axes[j]
        for ax in (ax_t, ax_z):
            _constraint_band(ax, ref, j)
            ax.plot(ref.t, ref.q_d[:, j], "k--", lw=1.2, label="q_d")
        for k, (r, lab) in enumerate(zip(results, labels)):
            c = COLORS[k % len(COLORS)]
            ax_t.plot(r.t, r.q[:, j], color=c, lw=1.1, label=lab)
            ax_z.plot(r.t, r.q[:, j], color=c, lw=1.1)
            ax_e.plot(r.t, r.q[:, j] - r.q_d[:, j], color=c, lw=0.9, label=lab)
            ax_u.plot(r.t, r.tau_sat[:, j], color=c, lw=0.7, label=lab)
        lo = min(np.min(ref.y_min[:, j]), min(np.min(r.q[:, j]) for r in results))
        hi = max(np.max(ref.y_max[:, j]), max(np.max(r.q[:, j]) for r in results))
        pad = 0.08 * (hi - lo)
        for ax in (ax_t, ax_z):
            ax.set_ylim(lo - pad, hi + pad)
        ax_z.set_xlim(0.0, zoom)
        ax_t.set_title(f"{name}: tracking and constraints")
        ax_z.set_title(f"{name}: first {zoom:g} s")
        ax_e.set_title(f"{name}: error e = q - q_d")
        ax_e.set_yscale("symlog", linthresh=1e-4)
        ax_e.axhline(0.0, color="k", lw=0.5)
        ax_u.set_title(f"{name}: applied torque tau_s")
        ax_t.set_ylabel("rad")
        ax_e.set_ylabel("rad")
        ax_u.set_ylabel("N*m")
        for ax in axes[j]:
            ax.grid(alpha=0.3)
            ax.set_xlabel("t (s)")
    axes[0][0].legend(loc="lower right", fontsize=8)
    axes[0][2].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_network(results: Sequence, path: str, title: str, labels: Sequence[str] = None) -> str:
    """Fig. 9: the network estimate f_hat against the true lumped f of eq. 11."""
    plt = _plt()
    labels = list(labels or [r.scenario for r in results])
    n = len(results[0].joints)
    fig, axes = plt.subplots(n, len(results), figsize=(7 * len(results), 3.2 * n), squeeze=False)
    for k, (r, lab) in enumerate(zip(results, labels)):
        for j, name in enumerate(r.joints):
            ax = axes[j][k]
            f = r.f_true[:, j]
            f_ext = f + (r.tau[:, j] - r.tau_sat[:, j])  # eq. 11's f without the -tau_n term
            ax.plot(r.t, f, color="0.7", lw=0.8, label="true f incl. -tau_n (off scale while saturated)")
            ax.plot(r.t, f_ext, color="k", lw=1.3, label="true modelling error + load part of f")
            ax.plot(r.t, r.f_hat[:, j], color="tab:red", lw=1.1, label="network f_hat")
            span = np.concatenate([f_ext, r.f_hat[:, j]])
            lo, hi = np.min(span), np.max(span)
            pad = 0.25 * (hi - lo) + 1e-3
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_title(f"{lab}, {name}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel("N*m")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_run(result, path: str) -> str:
    """One run: tracking with constraints, error, torque (command and applied) and gains."""
    plt = _plt()
    r = result
    n = len(r.joints)
    fig, axes = plt.subplots(n, 4, figsize=(17, 3.4 * n), squeeze=False)
    for j, name in enumerate(r.joints):
        ax_t, ax_e, ax_u, ax_k = axes[j]
        _constraint_band(ax_t, r, j)
        ax_t.plot(r.t, r.q_d[:, j], "k--", lw=1.2, label="q_d")
        ax_t.plot(r.t, r.q[:, j], color="tab:red", lw=1.1, label="q")
        lo = min(np.min(r.y_min[:, j]), np.min(r.q[:, j]))
        hi = max(np.max(r.y_max[:, j]), np.max(r.q[:, j]))
        pad = 0.08 * (hi - lo)
        ax_t.set_ylim(lo - pad, hi + pad)
        ax_t.set_title(f"{name}: tracking and constraints")
        ax_e.plot(r.t, r.q[:, j] - r.q_d[:, j], color="tab:red", lw=0.9)
        ax_e.set_yscale("symlog", linthresh=1e-4)
        ax_e.set_title(f"{name}: error e = q - q_d (rad)")
        ax_u.plot(r.t, np.clip(r.tau[:, j], -3 * abs(r.tau_max[j]), 3 * abs(r.tau_max[j])), color="0.6", lw=0.7,
                  label="command (clipped to 3x limit)")
        ax_u.plot(r.t, r.tau_sat[:, j], color="tab:blue", lw=0.9, label="applied tau_s")
        ax_u.set_title(f"{name}: torque (N*m)")
        ax_u.legend(fontsize=8)
        ax_k.plot(r.t, r.dk1[:, j], label="dk1", color="tab:green")
        ax_k.plot(r.t, r.dk2[:, j], label="dk2", color="tab:purple")
        ax_k.set_yscale("symlog", linthresh=1.0)
        ax_k.set_title(f"{name}: gains (1/s)")
        ax_k.legend(fontsize=8)
        for ax in axes[j]:
            ax.grid(alpha=0.3)
            ax.set_xlabel("t (s)")
    axes[0][0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{r.scenario} / {r.controller}")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
