"""Matplotlib figures from trial logs (see `metrics` for the log layout)."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_avic.io import results  # noqa: E402
from drake_avic.io.metrics import motion_axis_tracking_error  # noqa: E402

AXES = "xyz"


def plot_trial(log: Mapping[str, np.ndarray], path: Path, title: str = "") -> Path:
    """Tool position vs plan, tracking error, applied force vs target, stiffness."""
    t = log["t"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for j, c in enumerate(("C0", "C1", "C2")):
        ax[0].plot(t, log["desired_pose"][:, j], c + "--", lw=1)
        ax[0].plot(t, log["tool_pose"][:, j], c, lw=1.2, label=AXES[j])
    ax[0].set_ylabel("position (m)")
    ax[0].legend(loc="upper right", ncol=3, fontsize=8)
    ax[1].plot(t, 1e3 * motion_axis_tracking_error(log), "k", lw=1)
    ax[1].set_ylabel("tracking error,\nmotion axes (mm)")
    applied = -log["measured_force"]            # the force the tool applies to the environment
    for j, c in enumerate(("C0", "C1", "C2")):
        ax[2].plot(t, applied[:, j], c, lw=1, label=f"F{AXES[j]}")
        active = log["force_axes"][:, j] > 0.5
        if active.any():
            ax[2].plot(t, np.where(active, log["force_target"][:, j], np.nan), c + "--", lw=1)
    ax[2].set_ylabel("applied force (N)\n(dashed: target)")
    ax[2].legend(loc="upper right", ncol=3, fontsize=8)
    ax[3].plot(t, log["stiffness"][:, :3], lw=1)
    ax[3].set_ylabel("stiffness Kp (N/m)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def save_figure(fig, path: Path, dpi: int = 110) -> Path:
    """Write the figure atomically (results' temporary file, then a rename) and close it."""
    path = Path(path)
    try:
        return results._atomic(path, lambda f: fig.savefig(f, format=path.suffix.lstrip(".") or "png", dpi=dpi))
    finally:
        plt.close(fig)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    return save_figure(fig, path)


def plot_contact_learning(summary: Mapping, path: Path) -> Path:
    """Across trials (summary.json): task duration, each contact's impact force and its
    estimate's largest standard deviation (the learning of contact handling)."""
    trials = summary["trials"]
    k = [t["trial"] for t in trials]
    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    ax[0].plot(k, [t["duration_s"] for t in trials], "o-", label="task")
    ax[0].plot(k, [t["time_in_transition_s"] for t in trials], "s--", label="in transition")
    ax[0].axhline(summary["nominal_duration_s"], color="k", lw=0.8, ls=":", label="nominal")
    ax[0].set_ylabel("duration (s)")
    ax[0].legend(fontsize=8)
    names = sorted({c["name"] for t in trials for c in t["contacts"]})
    for name in names:
        rows = [(t["trial"], c) for t in trials for c in t["contacts"] if c["name"] == name]
        impacts = [(i, c["impact_force_N"]) for i, c in rows
                   if c.get("impact_force_N") is not None and not c.get("recontact")]
        if impacts:
            ax[1].plot(*zip(*impacts), "o-", label=name)
        ax[2].semilogy([i for i, _ in rows], [max(c["estimate_std"]) for _, c in rows], "o-", label=name)
    ax[1].set_ylabel("impact force (N)")
    target = summary.get("desired_impact_force_N")
    if target:
        ax[1].axhline(target, color="k", lw=0.8, ls=":", label="target")
    ax[2].set_ylabel("estimate std (m)")
    ax[2].set_xlabel("trial")
    ax[2].set_xticks(k)
    for a in ax:
        a.grid(alpha=0.3)
    if names:
        ax[1].legend(fontsize=8)
        ax[2].legend(fontsize=8)
    fig.suptitle(f"{summary['scenario']}: contact handling from trial to trial")
    return _save(fig, path)



def plot_profiles(path, v1: float = 1.2, v2: float = 0.5, T: float = 1.0, margin: float = 0.25):
    """fig:velprofeg: velocity v1 -> v2 in time T with matched position, acceleration and jerk,
    the C-infinity profile (left) beside the septic one (right). Saves to ``path``, returns it."""
    from drake_avic.core.motion.retiming import SEPTIC, SMOOTH, SpeedProfile

    t = np.linspace(-margin * T, (1.0 + margin) * T, 1501)
    fig, axes = plt.subplots(4, 2, figsize=(9, 8), sharex=True, sharey="row")
    rows = [("position", "arc_length"), ("velocity", "speed"), ("acceleration", "acceleration"),
            ("jerk", "jerk")]
    for col, blend in enumerate((SMOOTH, SEPTIC)):
        prof = SpeedProfile(v1, v2, 0.0, T, blend=blend)
        for row, (label, meth) in enumerate(rows):
            ax = axes[row, col]
            ax.plot(t, getattr(prof, meth)(t), lw=1.8, color=f"C{row}")
            for x in (0.0, T):
                ax.axvline(x, color="0.7", lw=0.8, ls="--")
            if col == 0:
                ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0, col].set_title(blend.name, fontsize=10)
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle(f"Velocity {v1:g} \u2192 {v2:g} in {T:g} s (fig:velprofeg)")
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
