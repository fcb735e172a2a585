"""Matplotlib figures from trial logs (see `metrics` for the log layout).

The figures are made with matplotlib's object API (`Figure`, no pyplot figure manager), so
they need no backend: a script writes them headless, and in a notebook (`%matplotlib inline`)
a returned figure shows inline, without this module switching the notebook's backend. Text
from the user (names of scenarios, contacts, fields) is drawn literally (`plain`: no mathtext)."""
from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from drake_avic.io import results
from drake_avic.io.metrics import motion_axis_tracking_error

AXES = "xyz"
# Force sign convention (docs/formats.md, "Trial logs"): the log's `measured_force` is the force
# the environment exerts ON the tool; the figures plot the force the tool APPLIES, its negative.
APPLIED_FORCE_LABEL = "force applied by the tool\n(\u2212measured_force)"
_AXIS_STYLES = (("C0", "-", 2.4), ("C1", "--", 1.6), ("C2", ":", 1.6))   # x, y, z: colour, dash, width


def plain(text) -> str:
    """Text from the user (a scenario's name, a contact's, a field's) as matplotlib draws it
    literally: `$` escaped, so that no pair of them starts mathtext (which can fail to parse)."""
    return str(text).replace("$", r"\$")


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
    fig = Figure(figsize=(10, 12))
    ax = fig.subplots(5, 1, sharex=True)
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
    fig.suptitle(plain(title))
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
    label = name if found is None else f"{name}: {found[1]}, not expected, discovered in trial {found[0]}"
    return plain(label)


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
    fig = Figure(figsize=(9, 9))
    ax = fig.subplots(3, 1, sharex=True)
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
    fig.suptitle(plain(f"{summary['scenario']}: contact handling from trial to trial"))
    return fig


def plot_profiles(path, v1: float = 1.2, v2: float = 0.5, T: float = 1.0, margin: float = 0.25):
    """fig:velprofeg: velocity v1 -> v2 in time T with matched position, acceleration and jerk,
    the C-infinity profile (left) beside the septic one (right). Saves to ``path``, returns it."""
    from drake_avic.core.motion.retiming import SEPTIC, SMOOTH, SpeedProfile

    t = np.linspace(-margin * T, (1.0 + margin) * T, 1501)
    fig = Figure(figsize=(9, 8))
    axes = fig.subplots(4, 2, sharex=True, sharey="row")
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


def diagram_figure(diagram, title: str = "") -> Figure:
    """A Drake `Diagram` drawn with matplotlib alone (no Graphviz `dot` binary needed): a box per
    subsystem in columns along the signal flow, an arrow per connected pair labelled with its
    ports (grey and curved when it feeds back), the exported inputs at the left and each
    system's exported outputs under its box."""
    systems = list(diagram.GetSystems())
    index = {id(s): i for i, s in enumerate(systems)}
    edges: dict[tuple[int, int], list[str]] = {}
    for (dst, _), (src, out) in diagram.connection_map().items():
        edges.setdefault((index[id(src)], index[id(dst)]), []).append(src.get_output_port(out).get_name())
    inputs = [(diagram.get_input_port(i).get_name(), index[id(s)])
              for i in range(diagram.num_input_ports())
              for s, _ in diagram.GetInputPortLocators(diagram.get_input_port(i).get_index())]
    outputs: dict[int, list[str]] = {}
    for i in range(diagram.num_output_ports()):
        src, _ = diagram.get_output_port_locator(diagram.get_output_port(i).get_index())
        outputs.setdefault(index[id(src)], []).append(diagram.get_output_port(i).get_name())
    # Columns: the longest path of forward connections (a depth-first walk in the order the
    # systems were added marks the feedback ones, which point back to a system on its stack).
    back: set[tuple[int, int]] = set()
    state: dict[int, int] = {}

    def walk(i: int) -> None:
        state[i] = 1
        for a, d in edges:
            if a == i and state.get(d) == 1:
                back.add((a, d))
            elif a == i and d not in state:
                walk(d)
        state[i] = 2

    for i in range(len(systems)):
        if i not in state:
            walk(i)
    rank = dict.fromkeys(range(len(systems)), 0)
    for _ in systems:
        for a, d in edges:
            if (a, d) not in back:
                rank[d] = max(rank[d], rank[a] + 1)
    columns: dict[int, list[int]] = {}
    for i in sorted(rank, key=lambda i: (rank[i], i)):
        columns.setdefault(rank[i], []).append(i)
    dx, dy = 3.4, 2.4
    pos = {i: (dx * r, -dy * row) for r, col in columns.items() for row, i in enumerate(col)}
    width, height = 2.0, 0.7
    n_cols, n_rows = max(columns) + 1, max(len(c) for c in columns.values())
    fig = Figure(figsize=(3.0 * n_cols + 3, 2.0 * n_rows + 1))
    ax = fig.subplots()
    for i, s in enumerate(systems):
        x, y = pos[i]
        ax.add_patch(Rectangle((x - width / 2, y - height / 2), width, height, fc="#e8f0fa", ec="C0"))
        ax.text(x, y + 0.1, s.get_name(), ha="center", va="center", fontsize=9, weight="bold")
        ax.text(x, y - 0.18, type(s).__name__, ha="center", va="center", fontsize=7, color="0.3")
        if i in outputs:
            ax.text(x - width / 2, y - height / 2 - 0.08, textwrap.fill("exports " + ", ".join(outputs[i]), 48),
                    ha="left", va="top", fontsize=6, color="C2")
    for (a, d), ports in edges.items():
        (xa, ya), (xd, yd) = pos[a], pos[d]
        feedback = (a, d) in back
        start, end = (xa + width / 2, ya + 0.15), (xd - width / 2, yd + 0.15)
        if feedback:        # from the top of the later box back to the top of the earlier one
            start, end = (xa, ya + height / 2), (xd + 0.3, yd + height / 2)
        ax.annotate("", xy=end, xytext=start,
                    arrowprops=dict(arrowstyle="-|>", color="0.55" if feedback else "C0", lw=1,
                                    connectionstyle=f"arc3,rad={0.4 if feedback else 0.0}"))
        label = ", ".join(ports[:2]) + (f" +{len(ports) - 2}" if len(ports) > 2 else "")
        lx, ly = start[0] + 0.3 * (end[0] - start[0]), start[1] + 0.3 * (end[1] - start[1])
        ax.text(lx, ly + (0.35 if feedback else 0.06), label, ha="center", fontsize=6,
                color="0.45" if feedback else "C0")
    for k, (name, i) in enumerate(inputs):
        x, y = pos[i]
        ax.annotate(name, xy=(x - width / 2, y - 0.2), xytext=(x - width / 2 - 0.3, y - height - 0.3 * k),
                    ha="right", va="center", fontsize=8, color="C3",
                    arrowprops=dict(arrowstyle="-|>", color="C3", lw=1))
    right = dx * (n_cols - 1) + width / 2 + 0.5
    ax.set_xlim(-width - 2.4, right)
    ax.set_ylim(-dy * (n_rows - 1) - 1.4, 1.6)
    ax.set_axis_off()
    ax.set_title(plain(title or diagram.get_name()), fontsize=10)
    ax.text(0.0, -0.02, "red: exported inputs; green: exported outputs; grey arrows feed back",
            transform=ax.transAxes, fontsize=7, color="0.4")
    fig.tight_layout()
    return fig


# A sweep's metrics that describe the machine, not the controller: not drawn.
_SWEEP_SKIP = ("wall_time_s", "real_time_factor", "completed", "duration_s")


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def sweep_figure(rows: Sequence[Mapping], axes: Sequence[tuple[str, bool]], metrics: Sequence[str],
                 title: str = "") -> Figure:
    """Each metric (a row of panels) against each swept axis (a column): one line per controller,
    the median over the cells at a value (seeds, and the other axes' values) and the interquartile
    band. A cell counts with its last trial (what it has learned by then); cells that raised an
    error have no trial and are left out. `axes`: (field, random); a random axis is binned into
    quantile bins, drawn at each bin's median. `rows`: sweep.csv's rows (text or numbers)."""
    last: dict[str, Mapping] = {}
    for row in rows:
        if str(row["trial"]) != "":
            last[row["cell"]] = row          # rows are in trial order: the last one wins
    cells = list(last.values())
    drawn = [m for m in metrics if m not in _SWEEP_SKIP
             and len({_number(c[m]) for c in cells if np.isfinite(_number(c[m]))}) > 1]
    controllers = list(dict.fromkeys(c["controller"] for c in cells))
    # A row of panels per metric, a column per axis; with one axis the metrics wrap, three a row.
    ncols = len(axes) if len(axes) > 1 else max(1, min(3, len(drawn)))
    nrows = max(1, -(-len(drawn) * len(axes) // ncols))
    fig = Figure(figsize=(4.2 * ncols, 3.0 * nrows), layout="constrained")
    grid = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for j, (name, random) in enumerate(axes):
        x_all = np.array([_number(c[name]) for c in cells])
        labels = None
        if not np.all(np.isfinite(x_all)):      # values that are not numbers (a point, a kind): in order
            labels = list(dict.fromkeys(str(c[name]) for c in cells))
            x_all = np.array([float(labels.index(str(c[name]))) for c in cells])
        if random:
            edges = np.unique(np.quantile(x_all, np.linspace(0, 1, min(8, max(2, len(x_all) // 3)) + 1)))
            group = np.clip(np.searchsorted(edges, x_all, side="right") - 1, 0, len(edges) - 2)
        else:
            group = np.unique(x_all, return_inverse=True)[1]
        for i, metric in enumerate(drawn):
            ax = grid[i * len(axes) + j]
            y_all = np.array([_number(c[metric]) for c in cells])
            for k, kind in enumerate(controllers):
                mine = np.array([c["controller"] == kind for c in cells]) & np.isfinite(y_all)
                groups = np.unique(group[mine])
                x = np.array([np.median(x_all[mine & (group == g)]) for g in groups])
                q = np.array([np.percentile(y_all[mine & (group == g)], (25, 50, 75)) for g in groups]).reshape(-1, 3)
                ax.fill_between(x, q[:, 0], q[:, 2], color=f"C{k}", alpha=0.25, linewidth=0)
                ax.plot(x, q[:, 1], color=f"C{k}", marker=_MARKERS[k % len(_MARKERS)], label=kind)
            if labels is not None:
                ax.set_xticks(range(len(labels)), [plain(label) for label in labels], fontsize=7)
            ax.set_xlabel(plain(name))
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
    for ax in grid[len(drawn) * len(axes):]:
        ax.set_visible(False)
    if drawn and controllers:
        grid[0].legend(title="median, IQR band", fontsize=8, title_fontsize=8)
    fig.suptitle(plain(title or "sweep"))
    return fig
