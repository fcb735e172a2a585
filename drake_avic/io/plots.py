"""Matplotlib figures from trial logs (see `metrics` for the log layout)."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from drake_avic.io import results  # noqa: E402
from drake_avic.io.metrics import motion_axis_tracking_error  # noqa: E402

AXES = "xyz"
# Force sign convention (docs/formats.md, "Trial logs"): the log's `measured_force` is the force
# the environment exerts ON the tool; the figures plot the force the tool APPLIES, its negative.
APPLIED_FORCE_LABEL = "force applied by the tool\n(\u2212measured_force)"
_AXIS_STYLES = (("C0", "-", 2.4), ("C1", "--", 1.6), ("C2", ":", 1.6))   # x, y, z: colour, dash, width


def _events(log: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(times of each contact felt: `collision_count` rising, the transition phases' mask:
    `transition_alpha` above 1 %); empty when the log has no contact handling."""
    t = log["t"]
    if "collision_count" not in log:
        return np.array([]), np.zeros(len(t), bool)
    count = log["collision_count"][:, 0]
    contacts = t[1:][np.diff(count) > 0]
    return contacts, log["transition_alpha"][:, 0] > 0.01


def _segment_times(log: Mapping[str, np.ndarray], segment_ends_s: Sequence[float] | None) -> np.ndarray:
    """When each plan segment ends, in simulated time (through the log's re-timed
    `plan_time` when present); the last segment's end is left out."""
    ends = np.asarray(segment_ends_s if segment_ends_s is not None else [], float)[:-1]
    if "plan_time" not in log or not len(ends):
        return ends
    plan_t, t = log["plan_time"][:, 0], log["t"]
    return np.array([t[min(np.searchsorted(plan_t, e), len(t) - 1)] for e in ends])


def plot_trial(log: Mapping[str, np.ndarray], path: Path, title: str = "",
               segment_ends_s: Sequence[float] | None = None) -> Path:
    """`trial_figure`, saved to `path`."""
    return _save(trial_figure(log, title, segment_ends_s), path)


def trial_figure(log: Mapping[str, np.ndarray], title: str = "",
                 segment_ends_s: Sequence[float] | None = None) -> Figure:
    """Tool position vs plan, tracking error, applied force vs target, translational and
    rotational stiffness; contacts felt (vertical lines), transition phases (shaded) and, with
    `segment_ends_s` (the plan's cumulative segment durations), the segment boundaries (dotted)."""
    t = log["t"]
    contacts, in_transition = _events(log)
    segments = _segment_times(log, segment_ends_s)
    fig, ax = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    for j, (c, _, _) in enumerate(_AXIS_STYLES):
        ax[0].plot(t, log["desired_pose"][:, j], c + "--", lw=1)
        ax[0].plot(t, log["tool_pose"][:, j], c, lw=1.2, label=AXES[j])
    ax[0].set_ylabel("tool position (m)\n(dashed: plan)")
    ax[1].plot(t, 1e3 * motion_axis_tracking_error(log), "k", lw=1)
    ax[1].set_ylabel("tracking error,\nmotion axes (mm)")
    applied = -log["measured_force"]
    for j, (c, _, _) in enumerate(_AXIS_STYLES):
        ax[2].plot(t, applied[:, j], c, lw=1, label=f"F{AXES[j]}")
        active = log["force_axes"][:, j] > 0.5
        if active.any():
            ax[2].plot(t, np.where(active, log["force_target"][:, j], np.nan), c + "--", lw=1)
    ax[2].set_ylabel(f"{APPLIED_FORCE_LABEL} (N)\n(dashed: target)")
    for j, (c, ls, lw) in enumerate(_AXIS_STYLES):   # equal gains lie on each other: dash and width tell them apart
        ax[3].plot(t, log["stiffness"][:, j], color=c, ls=ls, lw=lw, label=f"K{AXES[j]}")
        ax[4].plot(t, log["stiffness"][:, 3 + j], color=c, ls=ls, lw=lw, label=f"about {AXES[j]}")
    ax[3].set_ylabel("translational\nstiffness (N/m)")
    ax[4].set_ylabel("rotational\nstiffness (N\u00b7m/rad)")
    ax[4].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
        if in_transition.any():
            a.fill_between(t, 0, 1, where=in_transition, transform=a.get_xaxis_transform(),
                           color="tab:orange", alpha=0.12, lw=0)
        for x in contacts:
            a.axvline(x, color="tab:red", lw=1.0, alpha=0.8)
        for x in segments:
            a.axvline(x, color="0.4", lw=0.8, ls=":")
    for k, x in enumerate(contacts, 1):
        ax[0].annotate(f"contact {k}", (x, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                       textcoords="offset points", color="tab:red", fontsize=8)
    handles = []
    if len(contacts):
        handles.append(Line2D([], [], color="tab:red", lw=1.0, label="contact felt"))
    if in_transition.any():
        handles.append(Patch(color="tab:orange", alpha=0.25, label="transition phase"))
    if len(segments):
        handles.append(Line2D([], [], color="0.4", lw=0.8, ls=":", label="segment boundary"))
    for i in (0, 2, 3, 4):      # outside the plot area, on the right: never over the trace
        extra = handles if i == 0 else []
        ax[i].legend(handles=ax[i].get_legend_handles_labels()[0] + extra, loc="upper left",
                     bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    fig.suptitle(title)
    return fig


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


_MARKERS = "osD^vPX*"
_DASHES = ("-", "--", "-.", ":")


def _contact_names(trials) -> list[str]:
    """Every contact's name, in the order first met (the expected ones come first)."""
    return list(dict.fromkeys(c["name"] for t in trials for c in t["contacts"]))


def _contact_label(name: str, trials) -> str:
    found = next(((t["trial"], c["kind"]) for t in trials for c in t["contacts"]
                  if c["name"] == name and c.get("discovered")), None)
    return name if found is None else f"{name}: {found[1]}, not expected, discovered in trial {found[0]}"


def plot_contact_learning(summary: Mapping, path: Path) -> Path:
    """`contact_learning_figure`, saved to `path`."""
    return _save(contact_learning_figure(summary), path)


def contact_learning_figure(summary: Mapping) -> Figure:
    """Across trials (summary.json): task duration, each contact's impact force beside the
    trial's peak force, and each estimate's largest standard deviation, from the prior
    (trial 0) on: the learning of contact handling. One colour, marker and dash per contact
    in every panel, each contact's points offset a little along the trial axis."""
    trials = summary["trials"]
    k = [t["trial"] for t in trials]
    names = _contact_names(trials)
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(k, [t["duration_s"] for t in trials], "ko-", label="task")
    ax[0].plot(k, [t["time_in_transition_s"] for t in trials], "s--", color="0.5", label="in transition phases")
    ax[0].axhline(summary["nominal_duration_s"], color="k", lw=0.8, ls=":", label="nominal (plan)")
    ax[0].set_ylabel("duration (s)")
    ax[1].plot(k, [t["peak_force_N"] for t in trials], "k*-", ms=9,
               label="peak force of the trial (the press after contact)")
    for i, name in enumerate(names):
        style = dict(color=f"C{i % 10}", marker=_MARKERS[i % len(_MARKERS)], ls=_DASHES[i % len(_DASHES)],
                     label=_contact_label(name, trials))
        dx = 0.06 * (i - (len(names) - 1) / 2)          # lines on top of each other stay visible
        rows = [(t["trial"], c) for t in trials for c in t["contacts"] if c["name"] == name]
        impacts = [(i_ + dx, c["impact_force_N"]) for i_, c in rows
                   if c.get("impact_force_N") is not None and not c.get("recontact")]
        if impacts:
            ax[1].plot(*zip(*impacts), **style)
        prior = rows[0][1].get("prior_std") if not rows[0][1].get("discovered") else None
        std = ([(dx, max(prior))] if prior else []) + [(i_ + dx, max(c["estimate_std"])) for i_, c in rows]
        ax[2].semilogy(*zip(*std), **style)
    target = summary.get("desired_impact_force_N")
    if target:
        ax[1].axhline(target, color="tab:green", lw=1.2, ls=":", label=f"target impact force ({target:g} N)")
    ax[1].set_ylabel(f"{APPLIED_FORCE_LABEL}\nmagnitude (N)")
    ax[2].set_ylabel("estimate's largest\nstandard deviation (m)")
    ax[2].set_xlabel("trial (0: the prior, expected_contacts)")
    ax[2].set_xticks([0] + k)
    ax[2].set_xticklabels(["prior"] + [str(i) for i in k])
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    ax[1].set_title("impact force: the peak rise of the force along the contact normal in its impact window\n"
                    "peak force: the largest force of the trial", fontsize=8)
    fig.suptitle(f"{summary['scenario']}: contact handling from trial to trial")
    return fig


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
