"""H1: incremental forward models and AVIC against the classic adaptive controllers.

(a) `fig:exp-inc-compare-porridge`: one-step force predictions of the fixed GMM
(batch EM on the 0→80 N·s/m training run) and of the incremental model (AVIC
online, starting from what it learned in training) against the measured force
over the 0→150 N·s/m test run, RMS inside (b ≤ 80) and outside (b > 80) the
training range. Both predict on the same test run: the incremental model's
predictions are the ones AVIC made online; the fixed model is replayed on that
run's states.

(b) The controller comparison on `porridge` (test run) and `multi_spring`:
RMS and max tracking error, mean stiffness and lag for each controller.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_avic.io import metrics, results  # noqa: E402
from drake_avic.experiments.common import Job, lag_s, markdown_table, run_jobs  # noqa: E402
from drake_avic.core.estimators.forward_model import state_features  # noqa: E402
from drake_avic.io.plots import save_figure  # noqa: E402
from drake_avic.law_factory import fit_fixed_model  # noqa: E402

_logger = logging.getLogger(__name__)
TRAIN_DAMPING_END = 80.0
TEST_DAMPING_END = 150.0

#: label -> (overrides, trials). `fixed_gmm` gets its training log added per environment.
CONTROLLERS: dict[str, tuple[list[str], int]] = {
    "avic": (["controller.kind=avic"], 1),
    "impedance@Kmax": (["controller.kind=impedance", "controller.impedance_gains=max"], 1),
    "impedance@Kfree": (["controller.kind=impedance", "controller.impedance_gains=free"], 1),
    "fixed_gmm": (["controller.kind=fixed_gmm"], 1),
    "mrac ω=1.5": (["controller.kind=mrac", "controller.mrac_omega=1.5"], 1),
    "mrac ω=1": (["controller.kind=mrac", "controller.mrac_omega=1.0"], 1),
    "aic": (["controller.kind=aic"], 1),
    "bac": (["controller.kind=bac"], 30),
}
ENVIRONMENTS = {
    "porridge": {"train": [f"force_field.damping_end_N_s_m={TRAIN_DAMPING_END}"],
                 "test": [f"force_field.damping_end_N_s_m={TEST_DAMPING_END}"]},
    # The springs do not change: training and test are the same field.
    "multi_spring": {"train": [], "test": []},
}


def _slug(label: str) -> str:
    return label.replace("@", "_").replace(" ω=", "_w").replace(".", "")


def run(out_dir: Path, quick: bool = False, workers: int = 2) -> dict:
    """Run H1 into out_dir; returns the numbers (also in h1.json, h1.md and figures)."""
    out_dir = Path(out_dir)
    shorten = ["plan.segments[0].duration=6.0"] if quick else []
    _logger.info("H1: training runs")
    train = [Job(f"{env} training (avic)", env, out_dir / env / "train",
                 ENVIRONMENTS[env]["train"] + shorten + ["controller.kind=avic"]) for env in ENVIRONMENTS]
    run_jobs(train, workers)

    jobs = []
    for env in ENVIRONMENTS:
        train_dir = out_dir / env / "train"
        for label, (overrides, trials) in CONTROLLERS.items():
            extra = []
            if label == "fixed_gmm":
                extra = [f"controller.fixed_gmm_log={train_dir / 'trial_1' / 'log.npz'}"]
            jobs.append(Job(f"{env} {label}", env, out_dir / env / _slug(label),
                            ENVIRONMENTS[env]["test"] + shorten + overrides + extra,
                            trials=min(trials, 3) if quick else trials,
                            learned_state_from=train_dir / results.LEARNED_STATE if label == "avic" else None))
    _logger.info("H1: controller comparison")
    run_jobs(jobs, workers)

    predictions = _predictions(out_dir / "porridge")
    numbers = {"prediction": _prediction_comparison(predictions),
               "controllers": {env: _controller_table(out_dir / env) for env in ENVIRONMENTS}}
    _plot_predictions(predictions, out_dir / "fig_exp_inc_compare_porridge.png")
    for env in ENVIRONMENTS:
        _plot_tracking(out_dir / env, out_dir / f"fig_h1_tracking_{env}.png", env)
    results.write_json(out_dir / "h1.json", numbers)
    report = markdown(numbers)
    results.write_text(out_dir / "h1.md", report)
    return numbers


def _last_log(run_dir: Path) -> dict:
    summary = results.read_json(run_dir / results.SUMMARY)
    return results.read_log(run_dir / f"trial_{summary['trials'][-1]['trial']}" / "log.npz")


def _predictions(env_dir: Path) -> dict[str, np.ndarray]:
    """Measured ‖F‖ and both models' one-step predictions over the AVIC test run."""
    log = _last_log(env_dir / "avic")
    S = state_features(log["tool_velocity"][:, :3], log["tool_velocity"][:, 3:],
                       log["measured_force"], log["measured_torque"])
    fixed = fit_fixed_model(env_dir / "train" / "trial_1" / "log.npz")
    fixed_pred = np.array([fixed.predict(s)[0] for s in S[:-1]])
    online = np.linalg.norm(log["predicted_wrench"][:-1, :3], axis=1)     # AVIC's own, made at t for t+1
    duration = float(results.read_json(env_dir / "avic" / results.SUMMARY)["nominal_duration_s"])
    b = TEST_DAMPING_END * np.clip(log["t"][1:] / duration, 0.0, 1.0)
    return {"t": log["t"][1:], "measured": S[1:, 2], "incremental": online, "fixed": fixed_pred, "b": b,
            "moving": np.linalg.norm(log["desired_velocity"][1:, :3], axis=1) > 0.02}


def _prediction_comparison(p: dict[str, np.ndarray]) -> dict:
    out = {}
    for name, sel in (("inside_0_80", p["b"] <= TRAIN_DAMPING_END), ("outside_80_150", p["b"] > TRAIN_DAMPING_END)):
        sel = sel & p["moving"]
        out[name] = {m: float(np.sqrt(np.mean((p[m][sel] - p["measured"][sel]) ** 2))) for m in ("incremental", "fixed")}
    return out


def _controller_table(env_dir: Path) -> dict:
    table = {}
    for label, (_, trials) in CONTROLLERS.items():
        run_dir = env_dir / _slug(label)
        summary = results.read_json(run_dir / results.SUMMARY)
        last = summary["trials"][-1]
        log = _last_log(run_dir)
        table[label] = {"tracking_error_rms_m": last["tracking_error_rms_m"],
                        "tracking_error_max_m": last["tracking_error_max_m"],
                        "stiffness_mean_N_m": last["stiffness_mean_N_m"], "lag_s": lag_s(log),
                        "completed": last["completed"], "trials": len(summary["trials"]),
                        "rms_per_trial_m": [t["tracking_error_rms_m"] for t in summary["trials"]]}
    return table


def _plot_predictions(p: dict[str, np.ndarray], path: Path) -> None:
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(p["t"], p["measured"], "k", lw=1.5, label="measured ‖F‖")
    ax[0].plot(p["t"], p["fixed"], "C3", lw=1, label="fixed GMM (trained on 0–80)")
    ax[0].plot(p["t"], p["incremental"], "C0--", lw=1, label="incremental GMM (online)")
    ax[0].set_ylabel("force (N)")
    ax[0].legend(fontsize=8)
    ax[1].plot(p["t"], np.abs(p["fixed"] - p["measured"]), "C3", lw=1, label="fixed")
    ax[1].plot(p["t"], np.abs(p["incremental"] - p["measured"]), "C0", lw=1, label="incremental")
    ax[1].set_ylabel("|prediction error| (N)")
    ax[1].set_xlabel("time (s)")
    edge = p["t"][np.argmax(p["b"] > TRAIN_DAMPING_END)]
    for a in ax:
        a.axvline(edge, color="gray", ls=":")
        a.grid(alpha=0.3)
    ax[0].set_title("porridge test run, b: 0→150 N·s/m (dotted: b = 80, the end of the training range)")
    fig.tight_layout()
    save_figure(fig, path)


def _plot_tracking(env_dir: Path, path: Path, env: str) -> None:
    fig, ax = plt.subplots(2, 1, figsize=(9, 7))
    for label in CONTROLLERS:
        log = _last_log(env_dir / _slug(label))
        ax[0].plot(log["t"], 1e3 * metrics.motion_axis_tracking_error(log), lw=1, label=label)
    ax[0].set_ylabel("tracking error (mm)")
    ax[0].set_xlabel("time (s)")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=7, ncol=2)
    bac = results.read_json(env_dir / "bac" / results.SUMMARY)["trials"]
    ax[1].plot([t["trial"] for t in bac], [1e3 * t["tracking_error_rms_m"] for t in bac], "o-")
    ax[1].set_xlabel("BAC trial")
    ax[1].set_ylabel("RMS tracking error (mm)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"H1 controller comparison: {env}")
    fig.tight_layout()
    save_figure(fig, path)


def targets(numbers: dict) -> list[tuple[str, bool, str]]:
    """The issue's H1 targets: (target, met, the numbers behind it)."""
    pred = numbers["prediction"]
    out = [
        ("incremental RMS prediction error in 80–150 ≤ 1/3 of the fixed GMM's",
         pred["outside_80_150"]["incremental"] <= pred["outside_80_150"]["fixed"] / 3,
         f"{pred['outside_80_150']['incremental']:.3f} vs {pred['outside_80_150']['fixed']:.3f} N"),
        ("incremental RMS prediction error in 0–80 ≤ 1.2× the fixed GMM's",
         pred["inside_0_80"]["incremental"] <= 1.2 * pred["inside_0_80"]["fixed"],
         f"{pred['inside_0_80']['incremental']:.3f} vs {pred['inside_0_80']['fixed']:.3f} N"),
    ]
    for env, table in numbers["controllers"].items():
        a, k = table["avic"], table["impedance@Kmax"]
        out.append((f"{env}: AVIC RMS ≤ 1.2× impedance@Kmax with mean stiffness ≤ Kmax/2",
                    a["tracking_error_rms_m"] <= 1.2 * k["tracking_error_rms_m"] and a["stiffness_mean_N_m"] <= 1000.0,
                    f"{1e3 * a['tracking_error_rms_m']:.2f} vs {1e3 * k['tracking_error_rms_m']:.2f} mm, "
                    f"mean Kp {a['stiffness_mean_N_m']:.0f} N/m"))
        others = ["mrac ω=1.5", "mrac ω=1", "aic", "bac"]
        out.append((f"{env}: AVIC RMS below MRAC, AIC and BAC (after its trials)",
                    all(a["tracking_error_rms_m"] < table[o]["tracking_error_rms_m"] for o in others),
                    ", ".join(f"{o} {1e3 * table[o]['tracking_error_rms_m']:.2f} mm" for o in others)))
    return out


def markdown(numbers: dict) -> str:
    pred = numbers["prediction"]
    lines = ["## H1: incremental models and AVIC", "",
             "One-step force prediction on the porridge test run (RMS, N):", "",
             markdown_table(["range of b (N·s/m)", "fixed GMM", "incremental GMM"],
                            [["0–80 (inside training)", pred["inside_0_80"]["fixed"], pred["inside_0_80"]["incremental"]],
                             ["80–150 (outside)", pred["outside_80_150"]["fixed"], pred["outside_80_150"]["incremental"]]]),
             "", "![](fig_exp_inc_compare_porridge.png)", ""]
    for env, table in numbers["controllers"].items():
        rows = [[label, 1e3 * r["tracking_error_rms_m"], 1e3 * r["tracking_error_max_m"], r["stiffness_mean_N_m"],
                 1e3 * r["lag_s"], r["trials"], "yes" if r["completed"] else "NO"] for label, r in table.items()]
        lines += [f"Controller comparison, {env} (last trial):", "",
                  markdown_table(["controller", "RMS error (mm)", "max error (mm)", "mean Kp (N/m)", "lag (ms)",
                                  "trials", "completed"], rows), "", f"![](fig_h1_tracking_{env}.png)", ""]
    lines += ["Targets:", ""] + [f"- {'✅' if ok else '❌'} {name}: {detail}" for name, ok, detail in targets(numbers)]
    return "\n".join(lines) + "\n"
