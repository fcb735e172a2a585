"""H3 as a curve over wall friction, on the sweep engine (issue 13, item 5).

The paper's H3 claim: offline long-term prediction fails under an unseen change, online
adaptation keeps the controller reliable. Over wall friction 0.1 … 1.2 (the offline model is
trained on 0.1–0.7, `h3.FRICTIONS`), for several seeds (the sensor-noise stream):

* the constant-stiffness controller (H3's demonstration controller, 400 N/m) and AVIC each run
  the nominal `wall_friction` plan once, as the cells of one sweep (`sweep.run_sweep`);
* along the wall (the slide of segment 3, where x and z are force-controlled and y follows the
  plan) each run gives its y tracking RMS and its force-error RMS;
* the offline task-space model trained on 0.1–0.7 predicts each constant-stiffness run's wall
  friction force F_y long term (`h3.fit_and_predict`): its RMS and the share inside ±2σ after
  the wall contact (its coverage).

This module plans the cells and turns their logs into the curve; `h3` fits the model and runs it.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from drake_avic.experiments import sweep
from drake_avic.experiments.common import markdown_table
from drake_avic.io import plots, results
from drake_avic.io.metrics import FULL_FORCE_WEIGHT, force_axis_tracking_error

FRICTION_FIELD = "obstacles[0].friction"
CONTROLLERS = {"avic": "AVIC", "impedance": "constant stiffness"}
OFFLINE = "offline hybrid GP"
# The targets.
COVERAGE_DROP = 0.20            # offline coverage beyond the training range: ≥ 20 points below inside
AVIC_GROWTH = 1.5               # AVIC's RMS at the highest friction within 1.5x its median RMS over
#                                 the training range (one friction as the reference, as first posed,
#                                 swings with the curve's ripple: docs/experiments.md, H3 over friction)
AVIC_VS_CONSTANT = 0.5          # and at most half the constant-stiffness RMS there
REFERENCE_FRICTION = 0.6        # the first reference, still reported beside


@dataclass(frozen=True)
class CurveSettings:
    frictions: tuple[float, ...]
    seeds: int


FULL = CurveSettings(tuple(round(0.1 * k, 1) for k in range(1, 13)), 3)
QUICK = CurveSettings((0.6, 1.2), 1)


def plan(scenario_text: str, source: str, settings: CurveSettings, common: Sequence[str],
         constant_stiffness: Sequence[str]) -> sweep.SweepSpec:
    """One sweep: friction x seeds, AVIC then the constant-stiffness controller (its `--set`
    overrides `constant_stiffness`); `common` overrides go to every cell."""
    grid = [f"{FRICTION_FIELD}=" + ",".join(f"{f:g}" for f in settings.frictions)]
    avic = sweep.plan_sweep(scenario_text, source, grid, seeds=settings.seeds, controllers=["avic"],
                            trials=1, overrides=common)
    constant = sweep.plan_sweep(scenario_text, source, grid, seeds=settings.seeds, controllers=["impedance"],
                                trials=1, overrides=[*common, *constant_stiffness])
    cells = [{**c, "id": f"{i:04d}"} for i, c in enumerate(avic.cells + constant.cells)]
    return sweep.SweepSpec(scenario_text, source, avic.axes, cells, 1, list(common))


def log_path(curve_dir: Path, cell: Mapping) -> Path:
    return Path(curve_dir) / "cells" / cell["id"] / "trial_1" / "log.npz"


def label(cell: Mapping) -> str:
    """A cell's name in the offline model's predictions: `mu1.2/seed0`."""
    return f"mu{float(cell['values'][FRICTION_FIELD]):.1f}/seed{cell['seed']}"


def constant_stiffness_runs(curve_dir: Path, spec: sweep.SweepSpec) -> dict[str, Path]:
    """label -> log of every constant-stiffness cell (what the offline model predicts)."""
    return {label(c): log_path(curve_dir, c) for c in spec.cells if c["controller"] == "impedance"}


def wall_slide_metrics(log: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Along the wall: the ticks where x is fully force-controlled and the plan moves in y. The
    y tracking RMS (m) and the RMS of the force error on the force-controlled axes (N)."""
    along = (log["force_axes"][:, 0] >= FULL_FORCE_WEIGHT) & (np.abs(log["desired_velocity"][:, 1]) > 1e-6)
    if not along.any():
        raise ValueError("wall slide: no tick with x force-controlled while the plan moves along y")
    e_y = log["desired_pose"][along, 1] - log["tool_pose"][along, 1]
    force_error, _ = force_axis_tracking_error(log)
    return {"tracking_rms_m": float(np.sqrt(np.mean(e_y ** 2))),
            "force_error_rms_N": float(np.sqrt(np.mean(force_error[along] ** 2))),
            "friction_force_N": float(np.mean(np.abs(log["measured_force"][along, 1]))),
            "ticks": int(along.sum())}


def numbers(curve_dir: Path, spec: sweep.SweepSpec, offline: Mapping[str, Mapping],
            training_range: tuple[float, float]) -> dict:
    """The curve: per cell its metrics (and, for constant stiffness, the offline prediction's
    `offline[label]`: rms, inside_band_after_wall), per friction the medians over seeds, and the
    offline coverage inside and beyond the training range."""
    cells = []
    for cell in spec.cells:
        row = {"controller": cell["controller"], "friction": float(cell["values"][FRICTION_FIELD]),
               "seed": cell["seed"], **wall_slide_metrics(results.read_log(log_path(curve_dir, cell)))}
        if cell["controller"] == "impedance":
            p = offline[label(cell)]
            row.update(offline_rms_N=p["rms_after_wall"], offline_coverage=p["inside_band_after_wall"],
                       offline_band_N=p["mean_band_2sd"])
        cells.append(row)
    frictions = sorted({c["friction"] for c in cells})

    def median(kind: str, key: str, f: float) -> float:
        return float(np.median([c[key] for c in cells if c["controller"] == kind and c["friction"] == f]))

    per_friction = {f"{f:.1f}": {
        **{f"{kind}_{key}": median(kind, key, f) for kind in CONTROLLERS
           for key in ("tracking_rms_m", "force_error_rms_N", "friction_force_N")},
        "offline_rms_N": median("impedance", "offline_rms_N", f),
        "offline_band_N": median("impedance", "offline_band_N", f),
        "offline_coverage": median("impedance", "offline_coverage", f)} for f in frictions}
    low, high = training_range

    def coverage(inside: bool) -> float | None:
        values = [c["offline_coverage"] for c in cells if c["controller"] == "impedance"
                  and (low - 1e-9 <= c["friction"] <= high + 1e-9) == inside]
        return float(np.mean(values)) if values else None

    return {"frictions": frictions, "seeds": len({c["seed"] for c in spec.cells}),
            "training_range": [low, high], "cells": cells, "per_friction": per_friction,
            "offline_coverage_inside": coverage(True), "offline_coverage_beyond": coverage(False)}


def targets(curve: Mapping) -> list[tuple[str, bool, str]]:
    """The issue's H3 targets over friction: (target, met, the numbers behind it)."""
    out = []
    inside, beyond = curve["offline_coverage_inside"], curve["offline_coverage_beyond"]
    if inside is not None and beyond is not None:
        out.append((f"offline long-term ±2σ coverage of F_y beyond the training range ≥ {100 * COVERAGE_DROP:.0f} "
                    "points below inside", inside - beyond >= COVERAGE_DROP,
                    f"{100 * beyond:.0f} % beyond vs {100 * inside:.0f} % inside"))
    top = f"{max(curve['frictions']):.1f}"
    rows = curve["per_friction"]
    low, high = curve["training_range"]
    inside = [rows[f"{f:.1f}"]["avic_tracking_rms_m"] for f in curve["frictions"] if low - 1e-9 <= f <= high + 1e-9]
    if inside and float(top) > high + 1e-9:
        avic_top, avic_ref = rows[top]["avic_tracking_rms_m"], float(np.median(inside))
        constant_top = rows[top]["impedance_tracking_rms_m"]
        single = rows.get(f"{REFERENCE_FRICTION:.1f}", {}).get("avic_tracking_rms_m")
        beside = f"; against {REFERENCE_FRICTION:g} alone {avic_top / single:.2f}" if single else ""
        out.append((f"AVIC's tracking RMS along the wall at friction {top} within {AVIC_GROWTH:g}× its median "
                    f"RMS over the training range {low:g}–{high:g}", avic_top <= AVIC_GROWTH * avic_ref,
                    f"{1e3 * avic_top:.2f} vs {1e3 * avic_ref:.2f} mm (ratio {avic_top / avic_ref:.2f}{beside})"))
        out.append((f"AVIC's tracking RMS along the wall at friction {top} ≤ {AVIC_VS_CONSTANT:g}× constant "
                    "stiffness's", avic_top <= AVIC_VS_CONSTANT * constant_top,
                    f"{1e3 * avic_top:.2f} vs {1e3 * constant_top:.2f} mm (ratio {avic_top / constant_top:.3f})"))
    return out


def figure(curve: Mapping, title: str):
    """Tracking, force error and the offline model's error and coverage against wall friction
    (median and interquartile band over seeds; the training range shaded)."""
    metrics = {"tracking RMS along the wall (mm)": ("tracking_rms_m", 1e3),
               "force error RMS along the wall (N)": ("force_error_rms_N", 1.0),
               "offline F_y prediction RMS after the wall (N)": ("offline_rms_N", 1.0),
               "offline ±2σ coverage after the wall (%)": ("offline_coverage", 100.0)}
    rows = []
    for c in curve["cells"]:
        base = {"cell": f"{c['controller']}/{c['friction']}/{c['seed']}", "trial": 1, "wall friction": c["friction"]}
        rows.append({**base, "controller": CONTROLLERS[c["controller"]],
                     **{name: scale * c[key] for name, (key, scale) in metrics.items() if not key.startswith("offline")}})
        if "offline_rms_N" in c:
            rows.append({**base, "cell": base["cell"] + "/offline", "controller": OFFLINE,
                         **{name: scale * c[key] for name, (key, scale) in metrics.items() if key.startswith("offline")}})
    for row in rows:
        for name in metrics:
            row.setdefault(name, "")
    fig = plots.sweep_figure(rows, [("wall friction", False)], list(metrics), title)
    low, high = curve["training_range"]
    for ax in fig.axes:
        if ax.get_visible():
            ax.axvspan(low, high, color="0.85", zorder=0, lw=0)
    return fig


def markdown(curve: Mapping) -> list[str]:
    """The curve's table and figure, for h3.md."""
    rows = [[f, 1e3 * r["avic_tracking_rms_m"], 1e3 * r["impedance_tracking_rms_m"], r["avic_force_error_rms_N"],
             r["impedance_force_error_rms_N"], r["impedance_friction_force_N"], r["offline_rms_N"],
             r["offline_band_N"], f"{100 * r['offline_coverage']:.0f} %"] for f, r in curve["per_friction"].items()]
    low, high = curve["training_range"]
    inside, beyond = curve["offline_coverage_inside"], curve["offline_coverage_beyond"]
    lines = [
        f"H3 over wall friction (the offline model trained on {low:g}–{high:g}; medians over {curve['seeds']} "
        "seed(s); along the wall: the slide with x and z force-controlled):", "",
        markdown_table(["wall friction", "AVIC tracking (mm)", "constant-stiffness tracking (mm)",
                        "AVIC force error (N)", "constant-stiffness force error (N)", "friction force F_y (N)",
                        "offline F_y RMS (N)", "offline mean ±2σ (N)", "offline inside ±2σ"], rows), ""]
    if inside is not None and beyond is not None:
        lines += [f"Offline coverage: {100 * inside:.0f} % inside the training range, {100 * beyond:.0f} % beyond it.", ""]
    return lines + ["![](h3-friction.png)", ""]
