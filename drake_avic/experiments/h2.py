"""H2: contact modes detected, recognised and learned online (`sliding_surfaces`).

Runs AVIC with the ModeDetector on `sliding_surfaces` (10 N), again pressing 5 N
and 15 N, with the path reversed (S3 first) and with an injected sensor spike,
plus the constant-Kmax controller for the tracking comparison. From each run's
own logs: every true surface transition (where the tool's leading edge crosses
a patch edge) → detected or not, travel before detection, mode given,
confidence, runner-up; the mode count; the time at high stiffness for known and
for new modes; mean stiffness and RMS tracking error. Figures
`fig:diff_surf_mode_switch` and `fig:diff_surf_traj_stiff`.
"""
from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_avic.io import metrics, results  # noqa: E402
from drake_avic.experiments.common import Job, markdown_table, run_jobs  # noqa: E402
from drake_avic.io.plots import save_figure  # noqa: E402
from drake_avic.io.resources import builtin_diagrams  # noqa: E402
from drake_avic.config import load_scenario  # noqa: E402

_logger = logging.getLogger(__name__)
AVIC = ["controller.kind=avic", "mode_detection.enabled=true"]
REVERSED = ["plan.start=[0.55, 0.38, 0.30]", "plan.segments[0].to=[0.55, 0.38, 0.215]",
            "plan.segments[1].to=[0.55, -0.36, 0.215]", "plan.segments[2].to=[0.62, -0.36, 0.215]",
            "plan.segments[3].to=[0.62, 0.38, 0.215]", "plan.segments[4].to=[0.62, 0.38, 0.30]"]
SPIKE_AT_S = 4.6     # the tool is well inside S1 then


def _force(newton: float) -> list[str]:
    return [f"plan.segments[{i}].force=[0, 0, -{newton}]" for i in (1, 2, 3)]


RUNS = {
    "10 N": AVIC,
    "5 N": AVIC + _force(5),
    "15 N": AVIC + _force(15),
    "reversed": AVIC + REVERSED,
    "spike": AVIC + [f"sensor.spike_times_s=[{SPIKE_AT_S}]", "sensor.spike_force_N=[0, -6, 8]"],
    "impedance@Kmax": ["controller.kind=impedance", "controller.impedance_gains=max"] + [],
}
#: Runs that start from the modes and models the 10 N run learned: a change of normal
#: force or of direction must not make new modes.
CARRY_OVER = ("5 N", "15 N", "reversed")
HALF_TOOL_M = 0.04
DETECTION_WINDOW_M = 0.08     # a trigger this far past the leading edge still counts


def _slug(label: str) -> str:
    return label.replace(" ", "").replace("@", "_")


def surface_at(scenario, x: float, y: float) -> str:
    for s in scenario.surfaces:
        if abs(x - s.center[0]) <= s.size[0] / 2 and abs(y - s.center[1]) <= s.size[1] / 2:
            return s.name
    return "table"


def true_transitions(scenario, log: dict) -> list[dict]:
    """Where the tool's leading edge crosses from one surface to another (while in contact)."""
    p, v = log["tool_pose"][:, :3], log["tool_velocity"][:, :3]
    contact = log["measured_force"][:, 2] > 1.0
    out, previous = [], None
    for i in range(len(p)):
        speed = np.linalg.norm(v[i, :2])
        if not contact[i] or speed < 0.02:
            previous = None if not contact[i] else previous
            continue
        lead = p[i, :2] + HALF_TOOL_M * v[i, :2] / speed
        name = surface_at(scenario, *lead)
        if previous is not None and name != previous:
            out.append({"t": float(log["t"][i]), "position": p[i].tolist(), "from": previous, "to": name})
        previous = name
    return out


def _travel(log: dict) -> np.ndarray:
    v = np.linalg.norm(log["tool_velocity"][:, :3], axis=1)
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(log["t"]))])


def surface_modes(scenario, modes: list[dict], log: dict) -> dict[str, int]:
    """Which mode is each surface: the mode the detector settled on while fully on it."""
    p = log["tool_pose"][:, :2]
    out: dict[str, int] = {}
    for d in modes:
        if d["early"] or not (d["new"] or d["transition"]):
            continue
        x, y = d["position"][:2]
        names = {surface_at(scenario, x + dx, y + dy) for dx in (-HALF_TOOL_M, HALF_TOOL_M)
                 for dy in (-HALF_TOOL_M, HALF_TOOL_M)}
        if len(names) == 1 and log["measured_force"][np.argmin(np.linalg.norm(p - [x, y], axis=1)), 2] > 1.0:
            out.setdefault(names.pop(), d["mode"])
    return out


def transition_table(scenario, log: dict, modes: list[dict], names: dict[str, int] | None = None) -> list[dict]:
    travel = _travel(log)
    names = surface_modes(scenario, modes, log) if names is None else names
    decisions = [m for m in modes if m.get("transition") or m.get("new")]
    rows = []
    for tr in true_transitions(scenario, log):
        i0 = np.searchsorted(log["t"], tr["t"])
        hit = None
        for d in decisions:
            if d["trigger_t"] >= tr["t"] - 0.05:
                j = np.searchsorted(log["t"], d["trigger_t"])
                if travel[j] - travel[i0] <= DETECTION_WINDOW_M:
                    hit = (d, max(0.0, travel[j] - travel[i0]))
                break
        row = {"t": tr["t"], "from": tr["from"], "to": tr["to"], "detected": hit is not None}
        if hit:
            d, dist = hit
            row.update({"travel_before_detection_m": float(dist), "mode": d["mode"], "new": d["new"],
                        "right_mode": names.get(tr["to"]) == d["mode"],
                        "confidence": d["confidence"], "runner_up_confidence": d["runner_up_confidence"],
                        "stiff_s": d["t"] - d["trigger_t"]})
        rows.append(row)
    return rows


def run(out_dir: Path, quick: bool = False, workers: int = 2) -> dict:
    out_dir = Path(out_dir)
    runs = {k: v for k, v in RUNS.items() if not quick or k in ("10 N", "impedance@Kmax", "5 N")}
    first = [label for label in runs if label not in CARRY_OVER]
    _logger.info("H2: sliding_surfaces, learning from scratch")
    run_jobs([Job(f"sliding_surfaces {label}", "sliding_surfaces", out_dir / _slug(label), runs[label])
              for label in first], workers)
    _logger.info("H2: sliding_surfaces, starting from what the 10 N run learned")
    learned = out_dir / _slug("10 N") / results.LEARNED_STATE
    run_jobs([Job(f"sliding_surfaces {label}", "sliding_surfaces", out_dir / _slug(label), runs[label],
                  learned_state_from=learned) for label in runs if label in CARRY_OVER], workers)
    numbers = {}
    for label, overrides in runs.items():
        scenario = load_scenario(builtin_diagrams()["sliding_surfaces"], overrides)
        summary = results.read_json(out_dir / _slug(label) / results.SUMMARY)
        trial = summary["trials"][-1]
        log = results.read_log(out_dir / _slug(label) / "trial_1" / "log.npz")
        entry = {"tracking_error_rms_m": trial["tracking_error_rms_m"],
                 "stiffness_mean_N_m": trial["stiffness_mean_N_m"], "completed": trial["completed"],
                 "mode_count": trial["mode_count"]}
        if label != "impedance@Kmax":
            if label == "10 N":
                names = surface_modes(scenario, trial["modes"], log)
            rows = transition_table(scenario, log, trial["modes"], names)
            stiff_new = [d["t"] - d["trigger_t"] for d in trial["modes"] if d["new"] and d["trigger"] != "start"]
            stiff_known = [d["t"] - d["trigger_t"] for d in trial["modes"] if d["transition"] and not d["new"]]
            entry.update({"transitions": rows, "high_stiffness_new_s": float(np.mean(stiff_new)) if stiff_new else 0.0,
                          "high_stiffness_known_s": float(np.mean(stiff_known)) if stiff_known else 0.0,
                          "decisions": trial["modes"]})
            _plot_modes(log, trial["modes"], rows, out_dir / f"fig_diff_surf_mode_switch_{_slug(label)}.png", label)
        numbers[label] = entry
    _plot_stiffness(out_dir, out_dir / "fig_diff_surf_traj_stiff.png")
    results.write_json(out_dir / "h2.json", numbers)
    report = markdown(numbers)
    results.write_text(out_dir / "h2.md", report)
    return numbers


def _plot_modes(log, modes, rows, path, label):
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax[0].step(log["t"], log["mode"][:, 0], where="post", color="k", lw=1.2)
    ax[0].set_ylabel("mode")
    ax[1].plot(log["t"], log["in_detection"][:, 0], color="0.7", lw=0.8, label="in detection (Kmax)")
    for d in modes:
        if d["transition"] or d["new"]:
            ax[1].bar(d["t"], d["confidence"], width=0.12, color="C0")
            ax[1].bar(d["t"], d["runner_up_confidence"], width=0.12, color="C3")
            ax[0].annotate("N" if d["new"] else str(d["mode"]), (d["t"], d["mode"]), textcoords="offset points",
                           xytext=(2, 4), fontsize=8)
    for r in rows:
        for a in ax:
            a.axvline(r["t"], color="C2", ls=":", lw=1)
    ax[1].set_ylabel("confidence (blue)\nrunner-up (red)")
    ax[1].set_xlabel("time (s)  — dotted: true surface transitions")
    ax[0].set_title(f"fig:diff_surf_mode_switch — sliding_surfaces, {label}")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_stiffness(out_dir: Path, path: Path) -> None:
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for label, color in (("10 N", "C0"), ("impedance@Kmax", "C3")):
        log = results.read_log(out_dir / _slug(label) / "trial_1" / "log.npz")
        ax[0].plot(log["t"], log["stiffness"][:, 0], color, lw=1, label=label)
        ax[1].plot(log["t"], 1e3 * metrics.motion_axis_tracking_error(log), color, lw=1, label=label)
    ax[0].set_ylabel("Kp x (N/m)")
    ax[1].set_ylabel("tracking error (mm)")
    ax[1].set_xlabel("time (s)")
    ax[0].legend(fontsize=8)
    ax[0].set_title("fig:diff_surf_traj_stiff — AVIC with mode detection vs constant Kmax")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def targets(numbers: dict) -> list[tuple[str, bool, str]]:
    base, kmax = numbers["10 N"], numbers["impedance@Kmax"]
    out = []
    for label, n in numbers.items():
        if "transitions" not in n:
            continue
        rows = n["transitions"]
        late = [r for r in rows if not r["detected"] or r["travel_before_detection_m"] > 0.03]
        out.append((f"{label}: every surface transition detected within 3 cm", not late and bool(rows),
                    f"{len(rows)} transitions, worst {max((r.get('travel_before_detection_m', 1) for r in rows), default=0) * 100:.1f} cm"))
        revisits = [r for r in rows if r["detected"] and not r["new"]]
        ok = all(r["confidence"] >= 0.8 and r["runner_up_confidence"] <= 0.5 for r in revisits)
        out.append((f"{label}: revisits confidence ≥ 0.8, runner-up ≤ 0.5", ok and bool(revisits),
                    f"min confidence {min((r['confidence'] for r in revisits), default=0):.2f}, "
                    f"max runner-up {max((r['runner_up_confidence'] for r in revisits), default=0):.2f}"))
        wrong = [f"{r['from']}→{r['to']} as {r['mode']}" for r in rows if r["detected"] and not r["right_mode"]]
        out.append((f"{label}: each decision names the right surface", not wrong, ", ".join(wrong) or "all right"))
        out.append((f"{label}: one mode per surface plus free space (5)", n["mode_count"] == 5,
                    f"{n['mode_count']} modes"))
        if label in CARRY_OVER:
            new = [r for r in rows if r.get("new")]
            out.append((f"{label}: no new mode after the 10 N run", not new, f"{len(new)} new"))
    spike = numbers.get("spike")
    if spike is not None:
        at = [d for d in spike["decisions"] if abs(d["trigger_t"] - SPIKE_AT_S) < 0.05]
        out.append(("an isolated sensor spike: detection opened, no transition, no new mode",
                    bool(at) and all(not d["transition"] and not d["new"] for d in at) and spike["mode_count"] == 5,
                    f"{len(at)} decision(s) at the spike: " + ", ".join(
                        f"{d['trigger']} → {'no transition' if not d['transition'] else d['mode']}" for d in at)))
    out.append(("time at high stiffness, known mode ≤ ½ new mode",
                base["high_stiffness_known_s"] <= 0.5 * base["high_stiffness_new_s"],
                f"{base['high_stiffness_known_s']:.2f} s vs {base['high_stiffness_new_s']:.2f} s"))
    out.append(("mean stiffness ≤ 60 % Kmax, RMS ≤ 1.5× constant Kmax",
                base["stiffness_mean_N_m"] <= 1200 and base["tracking_error_rms_m"] <= 1.5 * kmax["tracking_error_rms_m"],
                f"{base['stiffness_mean_N_m']:.0f} N/m; {1e3 * base['tracking_error_rms_m']:.2f} vs "
                f"{1e3 * kmax['tracking_error_rms_m']:.2f} mm"))
    return out


def markdown(numbers: dict) -> str:
    lines = ["## H2: contact modes, sliding_surfaces", ""]
    for label, n in numbers.items():
        if "transitions" not in n:
            continue
        rows = [[f"{r['t']:.2f}", f"{r['from']} → {r['to']}", "yes" if r["detected"] else "NO",
                 f"{100 * r['travel_before_detection_m']:.1f}" if r["detected"] else "—",
                 f"{r.get('mode', '')}{' (N)' if r.get('new') else ''}",
                 "yes" if r.get("right_mode") else "NO", r.get("confidence", ""),
                 r.get("runner_up_confidence", "")] for r in n["transitions"]]
        lines += [f"### {label}: {n['mode_count']} modes; RMS {1e3 * n['tracking_error_rms_m']:.2f} mm, "
                  f"mean Kp {n['stiffness_mean_N_m']:.0f} N/m", "",
                  markdown_table(["t (s)", "transition", "detected", "travel before (cm)", "mode", "right surface",
                                  "confidence", "runner-up"], rows), "", f"![](fig_diff_surf_mode_switch_{_slug(label)}.png)", ""]
    lines += ["![](fig_diff_surf_traj_stiff.png)", "", "Targets:", ""]
    lines += [f"- {'✅' if ok else '❌'} {name}: {detail}" for name, ok, detail in targets(numbers)]
    return "\n".join(lines) + "\n"
