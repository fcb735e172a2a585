"""H4: learning where contacts happen, approaching them at a learned speed, switching smoothly.

(a) `multi_collision` over 5 trials from the paper's wrong initial guesses
(tab:contact_preds) with the desired impact force 8 N: per contact and trial
the estimate's error and standard deviation along the contact's axis, the
impact force and approach speed; the task duration per trial; and
`fig:expt_all_collisions` (speed, acceleration, force and controller
activation in the first and last trials). The base controller at the plan's
nominal speed (contact handling off) gives the impact forces without
anticipation.

(b) `impactless` over 3 trials: trial 1 discovers the A→B and B→A surface
changes (impact-less transitions, from the ModeDetector), trials 2 and 3
anticipate them; `fig:expt_cc_task2_trial_1` and
`fig:expt_cc_task2_trials_2and3` (speed, acceleration, force around each
transition) and the peak acceleration there per trial.

Every number comes from the runs' summary.json and logs.
"""
from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_avic.io import metrics, results  # noqa: E402
from drake_avic.experiments import h2  # noqa: E402
from drake_avic.experiments.common import Job, markdown_table, run_jobs  # noqa: E402
from drake_avic.core.events.collision_detection import CollisionDetector  # noqa: E402
from drake_avic.io.plots import save_figure  # noqa: E402
from drake_avic.io.resources import builtin_diagrams  # noqa: E402
from drake_avic.config import load_scenario  # noqa: E402

_logger = logging.getLogger(__name__)
AXES = "xyz"
ACCEL_WINDOW_S = 0.3        # peak acceleration within this of a surface change


def run(out_dir: Path, quick: bool = False, workers: int = 2) -> dict:
    """Run H4 into out_dir; returns the numbers (also in h4.json, h4.md and figures)."""
    out_dir = Path(out_dir)
    n_multi, n_impactless = (3, 2) if quick else (5, 3)
    _logger.info("H4: multi_collision with contact handling, the base controller at nominal speed, impactless")
    run_jobs([Job("multi_collision, contact handling", "multi_collision", out_dir / "multi_collision",
                  trials=n_multi),
              Job("multi_collision, base controller at nominal speed", "multi_collision", out_dir / "nominal",
                  ["contact_handling.enabled=false"]),
              Job("impactless, contact handling", "impactless", out_dir / "impactless", trials=n_impactless)],
             workers)
    numbers = {"collisions": _collisions(out_dir), "impactless": _impactless(out_dir)}
    _plot_collisions(out_dir, numbers["collisions"], out_dir / "fig_expt_all_collisions.png")
    _plot_impactless(out_dir, numbers["impactless"], [1], out_dir / "fig_expt_cc_task2_trial_1.png")
    _plot_impactless(out_dir, numbers["impactless"], list(range(2, n_impactless + 1)),
                     out_dir / "fig_expt_cc_task2_trials_2and3.png")
    results.write_json(out_dir / "h4.json", numbers)
    results.write_text(out_dir / "h4.md", markdown(numbers))
    return numbers


# ------------------------------------------------------------------ the true contacts


def true_contacts(scenario) -> dict[str, tuple[int, float]]:
    """Each expected collision's (axis, true position of the tool frame along it): where the tool's
    face meets the table top or the named obstacle's face, from the scene's geometry."""
    half = np.asarray(scenario.tool.size) / 2
    top = scenario.table.center[2] + scenario.table.size[2] / 2
    out = {}
    for ec in scenario.expected_contacts:
        if ec.kind != "collision":
            continue
        if ec.name == "table":
            out[ec.name] = (2, top + half[2])
            continue
        ob = next(o for o in scenario.obstacles if o.name == ec.name)
        seg = scenario.plan.segments[ec.segment]
        start = scenario.plan.start if ec.segment == 0 else scenario.plan.segments[ec.segment - 1].to
        motion = np.asarray(seg.to) - np.asarray(start)
        axis = int(np.argmax(np.abs(motion[:2])))
        sign = np.sign(motion[axis])
        face = ob.center[axis] - sign * ob.size[axis] / 2
        out[ec.name] = (axis, face - sign * half[axis])
    return out


# ------------------------------------------------------------------ (a) collisions


def _collisions(out_dir: Path) -> dict:
    scenario = load_scenario(builtin_diagrams()["multi_collision"])
    truth = true_contacts(scenario)
    summary = results.read_json(out_dir / "multi_collision" / results.SUMMARY)
    contacts = {name: {"axis": AXES[axis], "true_m": pos,
                       "initial_error_m": abs(next(ec.position for ec in scenario.expected_contacts
                                                   if ec.name == name)[axis] - pos),
                       "initial_std_m": next(ec.std for ec in scenario.expected_contacts if ec.name == name)[axis],
                       "trials": []} for name, (axis, pos) in truth.items()}
    other = []
    for trial in summary["trials"]:
        for rec in trial["contacts"]:
            if not rec["detected"]:            # known but not felt in this trial: "not felt" below
                continue
            if rec["name"] not in contacts:
                other.append({"trial": trial["trial"], **rec})
                continue
            c = contacts[rec["name"]]
            axis = AXES.index(c["axis"])
            c["trials"].append({
                "trial": trial["trial"], "error_m": abs(rec["estimate_mean"][axis] - c["true_m"]),
                "std_m": rec["estimate_std"][axis], "impact_force_N": rec.get("impact_force_N"),
                "approach_velocity_m_s": rec.get("approach_velocity_m_s"),
                "commanded_approach_velocity_m_s": rec.get("commanded_approach_velocity_m_s"),
                "measured_m": rec["measured_position"][axis]})
    nominal = results.read_json(out_dir / "nominal" / results.SUMMARY)["trials"][0]
    log = results.read_log(out_dir / "nominal" / "trial_1" / "log.npz")
    base_impacts = _impacts_from_log(log)
    return {"contacts": contacts, "unexpected": other,
            "durations_s": [t["duration_s"] for t in summary["trials"]],
            "time_in_transition_s": [t["time_in_transition_s"] for t in summary["trials"]],
            "completed": [t["completed"] for t in summary["trials"]],
            "nominal_duration_s": summary["nominal_duration_s"],
            "base_completed": nominal["completed"], "base_impacts_N": base_impacts,
            "desired_impact_force_N": scenario.desired_impact_force_N}


def _impacts_from_log(log: dict) -> list[float]:
    """Impact forces of the collisions in a log without contact handling (the same detector, offline)."""
    det = CollisionDetector(dt=float(np.median(np.diff(log["t"]))))
    for t, p, v, F in zip(log["t"], log["tool_pose"][:, :3], log["tool_velocity"][:, :3], log["measured_force"]):
        det.step(t, p, v, F)
    return [e.impact_force_N for e in det.events]


def _acceleration(log: dict) -> np.ndarray:
    acc = metrics.finite_difference(log["t"], log["tool_velocity"][:, :3])
    return np.linalg.norm(metrics.moving_average(acc, 10), axis=1)


def _plot_collisions(out_dir: Path, numbers: dict, path: Path) -> None:
    n = len(numbers["durations_s"])
    trials = [1, n] if n > 1 else [1]
    fig, ax = plt.subplots(4, len(trials), figsize=(6 * len(trials), 9), sharex="col", squeeze=False)
    for j, k in enumerate(trials):
        log = results.read_log(out_dir / "multi_collision" / f"trial_{k}" / "log.npz")
        t = log["t"]
        ax[0, j].plot(t, np.linalg.norm(log["tool_velocity"][:, :3], axis=1), label="tool")
        ax[0, j].plot(t, np.linalg.norm(log["desired_velocity"][:, :3], axis=1), "--", label="desired")
        ax[1, j].plot(t, _acceleration(log))
        ax[2, j].plot(t, np.linalg.norm(log["measured_force"], axis=1))
        alpha = log["transition_alpha"][:, 0]
        ax[3, j].plot(t, 1 - alpha, label="base (AVIC)")
        ax[3, j].plot(t, alpha, label="transition-phase")
        ax[0, j].set_title(f"trial {k}: {numbers['durations_s'][k - 1]:.1f} s")
        ax[3, j].set_xlabel("t (s)")
    for a, label in zip(ax[:, 0], ("speed (m/s)", "|a| (m/s²)", "|F| (N)", "activation")):
        a.set_ylabel(label)
    ax[0, 0].legend()
    ax[3, 0].legend()
    for a in ax.flat:
        a.grid(alpha=0.3)
    fig.suptitle("fig:expt_all_collisions — multi_collision, first and last trial")
    fig.tight_layout()
    save_figure(fig, path)


# ------------------------------------------------------------------ (b) impact-less


def _impactless(out_dir: Path) -> dict:
    """Per trial, each true A/B crossing (the tool's leading edge over the boundary): the peak
    acceleration within ACCEL_WINDOW_S of it, and the impact-less contact record that caught it."""
    scenario = load_scenario(builtin_diagrams()["impactless"])
    patches = {s.name for s in scenario.surfaces}
    summary = results.read_json(out_dir / "impactless" / results.SUMMARY)
    trials = []
    for trial in summary["trials"]:
        log = results.read_log(out_dir / "impactless" / f"trial_{trial['trial']}" / "log.npz")
        acc = _acceleration(log)
        records = [r for r in trial["contacts"] if r["kind"] == "impactless" and r["detected"]]
        crossings = []
        for tr in h2.true_transitions(scenario, log):
            if {tr["from"], tr["to"]} <= patches:
                near = np.abs(log["t"] - tr["t"]) <= ACCEL_WINDOW_S
                rec = min(records, key=lambda r: abs(r["t"] - tr["t"]), default=None)
                if rec is not None and abs(rec["t"] - tr["t"]) > 1.0:
                    rec = None
                crossings.append({
                    "change": f"{tr['from']}→{tr['to']}", "t": tr["t"],
                    "peak_acceleration_m_s2": float(acc[near].max()),
                    "record": rec and rec["name"], "discovered": bool(rec and rec["discovered"]),
                    "detected_after_s": rec and rec["t"] - tr["t"],
                    "prior_std_m": max(rec["prior_std"]) if rec and rec["prior_std"] else None,
                    "estimate_std_m": max(rec["estimate_std"]) if rec else None})
        caught = {c["record"] for c in crossings}
        trials.append({"trial": trial["trial"], "completed": trial["completed"], "duration_s": trial["duration_s"],
                       "time_in_transition_s": trial["time_in_transition_s"], "crossings": crossings,
                       "other_mode_changes": [{"name": r["name"], "t": r["t"], "position": r["measured_position"]}
                                              for r in records if r["name"] not in caught]})
    return {"trials": trials}


def _plot_impactless(out_dir: Path, numbers: dict, which: list[int], path: Path) -> None:
    rows = [t for t in numbers["trials"] if t["trial"] in which]
    changes = sorted({c["change"] for t in numbers["trials"] for c in t["crossings"]})
    if not rows or not changes:
        return
    fig, ax = plt.subplots(3, len(changes), figsize=(6 * len(changes), 7), squeeze=False)
    for tr in rows:
        log = results.read_log(out_dir / "impactless" / f"trial_{tr['trial']}" / "log.npz")
        acc = _acceleration(log)
        for j, change in enumerate(changes):
            for c in (c for c in tr["crossings"] if c["change"] == change):
                w = np.abs(log["t"] - c["t"]) <= 1.0
                t = log["t"][w] - c["t"]
                how = "discovered" if c["discovered"] else "anticipated" if c["record"] else "missed"
                ax[0, j].plot(t, np.linalg.norm(log["tool_velocity"][w, :3], axis=1),
                              label=f"trial {tr['trial']} ({how})")
                ax[1, j].plot(t, acc[w])
                ax[2, j].plot(t, np.linalg.norm(log["measured_force"][w], axis=1))
            ax[0, j].set_title(change)
            ax[0, j].legend(fontsize=8)
    for a, label in zip(ax[:, 0], ("speed (m/s)", "|a| (m/s²)", "|F| (N)")):
        a.set_ylabel(label)
    for a in ax[2]:
        a.set_xlabel("t − crossing (s)")
    for a in ax.flat:
        a.grid(alpha=0.3)
    label = "fig:expt_cc_task2_trial_1" if which == [1] else "fig:expt_cc_task2_trials_2and3"
    fig.suptitle(f"{label} — impactless, around each surface change (the tool's leading edge crossing)")
    fig.tight_layout()
    save_figure(fig, path)


# ------------------------------------------------------------------ targets and report


def _after(c: dict, trial: int) -> dict | None:
    return next((r for r in c["trials"] if r["trial"] == trial), None)


def targets(numbers: dict) -> list[tuple[str, bool, str]]:
    col, imp = numbers["collisions"], numbers["impactless"]
    out = []
    at3 = {name: _after(c, 3) for name, c in col["contacts"].items()}
    ok = all(r is not None and r["error_m"] <= 0.005 and r["std_m"] <= 0.010 for r in at3.values())
    out.append(("contact error ≤ 5 mm and std ≤ 10 mm for all three contacts after trial 3", ok, ", ".join(
        f"{n} {1e3 * r['error_m']:.1f}±{1e3 * r['std_m']:.1f} mm" if r else f"{n} not felt" for n, r in at3.items())))
    n = len(col["durations_s"])
    F_d = col["desired_impact_force_N"]
    last = {name: _after(c, n) for name, c in col["contacts"].items()}
    ok = all(r is not None and abs(r["impact_force_N"] - F_d) <= 0.1 * F_d for r in last.values())
    out.append((f"impact force within ±10 % of {F_d:g} N for all three contacts by trial {n}", ok, ", ".join(
        f"{n_} {r['impact_force_N']:.1f} N" if r else f"{n_} not felt" for n_, r in last.items())))
    d = col["durations_s"]
    out.append((f"duration of trial {n} ≤ 0.64 × trial 1 and ≤ 1.25 × nominal",
                d[-1] <= 0.64 * d[0] and d[-1] <= 1.25 * col["nominal_duration_s"],
                f"{d[-1]:.2f} s vs {d[0]:.2f} s ({d[-1] / d[0]:.2f}×) and nominal {col['nominal_duration_s']:.2f} s "
                f"({d[-1] / col['nominal_duration_s']:.2f}×)"))
    anticipated = max((r["impact_force_N"] for r in last.values() if r), default=np.inf)
    base = max(col["base_impacts_N"], default=0.0)
    out.append(("peak impact force with anticipation ≤ ½ the base controller's at nominal speed",
                anticipated <= 0.5 * base, f"{anticipated:.1f} N vs {base:.1f} N"))
    first, final = imp["trials"][0], imp["trials"][-1]
    acc1 = max((c["peak_acceleration_m_s2"] for c in first["crossings"]), default=0.0)
    accn = max((c["peak_acceleration_m_s2"] for c in final["crossings"]), default=np.inf)
    out.append((f"impactless: peak acceleration at the surface changes in trial {final['trial']} ≤ ½ trial 1",
                accn <= 0.5 * acc1, f"{accn:.3f} vs {acc1:.3f} m/s²"))
    found = {c["change"]: c["record"] for c in first["crossings"] if c["discovered"]}
    again = {c["change"]: c["record"] for c in final["crossings"] if c["record"] and not c["discovered"]}
    ok = len(found) == len(first["crossings"]) >= 2 and all(again.get(k) == v for k, v in found.items())
    out.append(("impactless: trial 1 discovers every surface change, the last trial anticipates each", ok,
                f"trial 1: {found}; trial {final['trial']}: {again}"))
    return out


def markdown(numbers: dict) -> str:
    col, imp = numbers["collisions"], numbers["impactless"]
    n = len(col["durations_s"])
    lines = ["## H4: contact anticipation, transition-phase control and retiming", "",
             "### multi_collision: estimated contact positions (tab:contact_preds)", ""]
    header = ["contact (axis)", "initial"] + [f"trial {k}" for k in range(1, n + 1)]
    rows = []
    for name, c in col["contacts"].items():
        cells = [f"{name} ({c['axis']})", f"{1e3 * c['initial_error_m']:.0f} ± {1e3 * c['initial_std_m']:.0f}"]
        for k in range(1, n + 1):
            r = _after(c, k)
            cells.append(f"{1e3 * r['error_m']:.2f} ± {1e3 * r['std_m']:.2f}" if r else "not felt")
        rows.append(cells)
    lines += [markdown_table(header, rows), "", "Error of the estimate (mm) along the contact's axis against the "
              "true contact (from the scene's geometry), after the trial's update, ± its standard deviation. "
              "The paper, after trial 5: 16 ± 39, 11 ± 40, 18 ± 36 mm.", "",
              "### multi_collision: impacts per trial", ""]
    rows = []
    for name, c in col["contacts"].items():
        for r in c["trials"]:
            rows.append([name, r["trial"], r["impact_force_N"], r["approach_velocity_m_s"],
                         r["commanded_approach_velocity_m_s"] if r["commanded_approach_velocity_m_s"] else "—"])
    lines += [markdown_table(["contact", "trial", "impact force (N)", "measured approach (m/s)",
                              "commanded approach (m/s)"], rows), "",
              f"Base controller at nominal speed: impacts {', '.join(f'{f:.1f}' for f in col['base_impacts_N'])} N.",
              "", markdown_table(["trial", "duration (s)", "time in transition (s)", "completed"],
                                 [[k + 1, d, tt, c] for k, (d, tt, c) in enumerate(
                                     zip(col["durations_s"], col["time_in_transition_s"], col["completed"]))]),
              "", f"Nominal plan duration {col['nominal_duration_s']:.2f} s.", ""]
    if col["unexpected"]:
        lines += [f"Other contact changes felt: {', '.join(sorted({u['name'] for u in col['unexpected']}))}.", ""]
    lines += ["![](fig_expt_all_collisions.png)", "", "### impactless: surface changes", ""]
    rows = [[t["trial"], c["change"], f"{c['t']:.2f}",
             ("discovered" if c["discovered"] else "anticipated") if c["record"] else "missed",
             c["record"] or "—", c["detected_after_s"] if c["record"] else "—",
             c["prior_std_m"] if c["prior_std_m"] is not None else "—",
             c["estimate_std_m"] if c["estimate_std_m"] is not None else "—", c["peak_acceleration_m_s2"]]
            for t in imp["trials"] for c in t["crossings"]]
    lines += [markdown_table(["trial", "change", "t (s)", "", "belief", "detected after (s)",
                              "region std before (m)", "std after (m)", "peak |a| ±0.3 s (m/s²)"], rows), "",
              "Other mode changes the detector reported (they become impact-less beliefs too): " + "; ".join(
                  f"trial {t['trial']}: " + ", ".join(f"{o['name']} at x {o['position'][0]:.3f} y {o['position'][1]:.3f}"
                                                      for o in t["other_mode_changes"])
                  for t in imp["trials"] if t["other_mode_changes"]) + ".", "",
              "| trial | duration (s) | time in transition (s) |", "|---|---|---|"]
    lines += [f"| {t['trial']} | {t['duration_s']:.2f} | {t['time_in_transition_s']:.2f} |" for t in imp["trials"]]
    lines += ["", "![](fig_expt_cc_task2_trial_1.png)", "", "![](fig_expt_cc_task2_trials_2and3.png)", "",
              "Targets:", ""]
    lines += [f"- {'✅' if ok else '❌'} {name}: {detail}" for name, ok, detail in targets(numbers)]
    return "\n".join(lines) + "\n"
