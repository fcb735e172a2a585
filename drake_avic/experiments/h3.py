"""H3: offline long-term prediction (Khader et al. 2020) against online learning (sec:exp-hyb-sys).

The scene is `wall_friction` (fig:pb-shahbaz-task): down to the table, slide
along +x into a wall, slide along the wall in +y pressing table (10 N) and wall
(30 N). Training sets are repeated demonstrations with a fixed-stiffness
impedance controller; each demonstration has its own start (±2 cm, ±5 mm),
segment durations (±15 %) and sensor-noise stream (0.05 N), so that the
demonstrations differ as repeated human-free trials do. The test runs use the
nominal plan at the unseen wall friction 0.9 (and, as a control, at 0.6).

The baseline is `baselines.offline_gp.OfflineHybridGPModel` (DP-GMM modes, SVC
guards, one GP per mode, unscented long-term prediction):

(i)   joint space, fig:shahbaz-js-1and2: trained on wall friction 0.6, and on
      0.1–0.7, with a medium stiffness (400 N/m); tested on 0.9.
(ii)  joint space with a high stiffness (2000 N/m), fig:shahbaz-js-3.
(iii) task space, long-term p(F_{t+1} | F_t, v_t), fig:shahbaz-ts-lt.
(iv)  task space, one step: the baseline given the measured (F_t, v_t) at every
      1 ms tick against our AVIC forward model (eq:w1-fmodel_function), learned
      online in an AVIC run at friction 0.9 that starts from AVIC runs on 0.1–0.7,
      fig:shahbaz-ts-st-compare (a: fig:shahbaz-ts-st, b: fig:shahbaz-hsavic-ts).

Joint-space state: the positions of joints 1, 2, 4 and 6 (those that carry the
tool; 3 and 5 stay near zero and 7 turns with 1 to hold the yaw), sampled every
10 ms; action: the plan's desired tool position and velocity. With the joint
velocities in the state too (the paper's choice), the 10 ms GP rollout left the
demonstrations within about a second even on a training demonstration (RMS
0.1–0.3 rad on joint 1, measured while building this), so velocities enter only
through the action. Task-space state: the measured force F (3), action: the
tool's linear velocity, at the 1 ms control tick (training samples every 10th
ms), the same horizon as AVIC's forward model. Every model is also fitted with
a single mode (`max_modes=1`, "one GP") as an ablation of the hybrid structure.

AVIC's forward model predicts magnitudes D̂_{t+1} = [‖F‖, ‖τ‖]. Its force
prediction is F̂_{t+1} = ‖F̂_{t+1}‖ F_t / ‖F_t‖; it is recomputed by replaying
the model (from the learned state the AVIC test run started with) on the test
run's own states, tick by tick as the controller learns (update, then predict),
and checked against the run's logged feed-forward `predicted_wrench`; the
feed-forward itself (its y component, opposite the motion) is reported too.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_avic.io import results  # noqa: E402
from drake_avic.experiments import cluster, h3_curve, sweep  # noqa: E402
from drake_avic.experiments.common import Job, markdown_table, run_job  # noqa: E402
from drake_avic.io.plots import save_figure  # noqa: E402
from drake_avic.io.resources import builtin_diagrams  # noqa: E402
from drake_avic.config import load_scenario  # noqa: E402

_logger = logging.getLogger(__name__)
DIAGRAM = "wall_friction"
TEST_FRICTION = 0.9
SINGLE_FRICTION = 0.6
FRICTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
MEDIUM_N_M = 400.0
HIGH_N_M = 2000.0
FORCE_NOISE_N = 0.05
START_JITTER_M = np.array([0.02, 0.02, 0.005])
DURATION_JITTER = 0.15
JOINTS = (0, 1, 3, 5)           # joints 1, 2, 4, 6 (0-based)
JS_STEP = 10                    # log rows (1 ms each) per joint-space step
TS_STRIDE = 10                  # one-step task-space model: a 1 ms transition every 10th ms
TS_LONG_TERM_STEP = 10          # long-term task-space model: 10 ms steps
GP_AMPLITUDE_BOUNDS = (1e-2, 4.0)       # normalised signal variance: no wild prior far from the data
GP_LENGTH_SCALE_BOUNDS = (0.3, 1e3)     # standardised inputs: no overfitting of near-constant outputs
CONTACT_N = 3.0                 # a contact is felt beyond this force
LARGEST_CHANGES = 0.02          # the share of ticks with the largest |ΔF_y| (impacts, the stop)
ONE_STEP_BASELINE = "baseline (hybrid GP)"
ONE_STEP_OURS = "AVIC forward model (online)"
ONE_STEP_HOLD = "zero-order hold (F_{t+1} = F_t)"
SEED_BASE = {"medium": 10_000, "high": 20_000, "avic": 30_000}
TEST_SEED = 999


@dataclass(frozen=True)
class Settings:
    """How much of H3 to run (`FULL` or `QUICK`)."""

    frictions: tuple[float, ...]        # training range (0.6 is always added)
    demos_per_friction: int
    single_demos: int                   # demonstrations at 0.6 for "trained on 0.6"
    avic_training: tuple[float, ...]    # AVIC runs before its test run, in order
    gp_points: int                      # max_points_per_mode
    guard_C: tuple[float, ...]
    guard_gamma: tuple[float, ...]
    curve: h3_curve.CurveSettings        # H3 over wall friction


FULL = Settings(FRICTIONS, 3, 8, FRICTIONS, 300, (10.0, 100.0), (0.03, 0.1), h3_curve.FULL)
QUICK = Settings((0.1, 0.4, 0.7), 1, 3, (0.7,), 150, (100.0,), (0.1,), h3_curve.QUICK)


# ----------------------------------------------------------------------- runs
def controller_overrides(controller: str) -> list[str]:
    """`medium` / `high`: constant-stiffness impedance; `avic`: our controller."""
    if controller == "avic":
        return ["controller.kind=avic"]
    if controller not in ("medium", "high"):
        raise ValueError(f"controller must be 'medium', 'high' or 'avic', not {controller!r}")
    k = MEDIUM_N_M if controller == "medium" else HIGH_N_M
    return ["controller.kind=impedance", "controller.impedance_gains=max",
            f"controller.stiffness_max=[{k:g}, {k:g}, {k:g}, 150, 150, 150]"]


def run_overrides(controller: str, friction: float, seed: int, jitter: bool) -> list[str]:
    """Overrides of one run: controller, wall friction, noise stream and (demonstrations) jitter."""
    if not 0.0 <= friction <= 2.0:
        raise ValueError(f"wall friction must lie in [0, 2], got {friction}")
    out = controller_overrides(controller) + [
        f"obstacles[0].friction={friction:g}", f"sensor.force_noise_std={FORCE_NOISE_N:g}", f"seed={seed}"]
    if jitter:
        base = load_scenario(builtin_diagrams()[DIAGRAM])
        rng = np.random.default_rng(seed)
        start = np.asarray(base.plan.start) + rng.uniform(-1.0, 1.0, 3) * START_JITTER_M
        out.append("plan.start=[" + ", ".join(f"{v:.4f}" for v in start) + "]")
        for k, segment in enumerate(base.plan.segments[:3]):         # the hold keeps its length
            scale = rng.uniform(1.0 - DURATION_JITTER, 1.0 + DURATION_JITTER)
            out.append(f"plan.segments[{k}].duration={segment.duration * scale:.4f}")
    return out


def _mu(friction: float) -> str:
    return f"mu{friction:.1f}"


def demo_dir(out_dir: Path, controller: str, friction: float, index: int) -> Path:
    return Path(out_dir) / "runs" / controller / f"{_mu(friction)}_demo{index + 1}"


def test_dir(out_dir: Path, controller: str, friction: float) -> Path:
    return Path(out_dir) / "runs" / "test" / f"{controller}_{_mu(friction)}"


def avic_dirs(out_dir: Path, settings: Settings) -> tuple[list[Path], Path]:
    base = Path(out_dir) / "runs" / "avic"
    return [base / f"train{i + 1}_{_mu(f)}" for i, f in enumerate(settings.avic_training)], base / "test_mu0.9"


def demo_sets(settings: Settings) -> dict[str, list[tuple[str, float, int]]]:
    """Training sets: (controller, friction, demonstration index) per set."""
    frictions = sorted(set(settings.frictions) | {SINGLE_FRICTION})
    n = settings.demos_per_friction
    return {
        "single": [("medium", SINGLE_FRICTION, i) for i in range(settings.single_demos)],
        "range": [("medium", f, i) for f in frictions for i in range(n)],
        "high": [("high", f, i) for f in frictions for i in range(n)],
    }


def _tasks(out_dir: Path, settings: Settings) -> list[list[Job]]:
    """Every simulation, as chains of jobs (a chain runs in order in one worker)."""
    demos = sorted({d for s in demo_sets(settings).values() for d in s})
    chains: list[list[Job]] = []
    train, test = avic_dirs(out_dir, settings)
    chain, previous = [], None
    for i, (f, d) in enumerate(zip(settings.avic_training, train)):
        chain.append(Job(f"H3 avic training {i + 1}/{len(train)} ({_mu(f)})", DIAGRAM, d,
                         run_overrides("avic", f, SEED_BASE["avic"] + i, jitter=False),
                         learned_state_from=previous))
        previous = d / results.LEARNED_STATE
    chain.append(Job("H3 avic test (mu0.9)", DIAGRAM, test,
                     run_overrides("avic", TEST_FRICTION, TEST_SEED, jitter=False), learned_state_from=previous))
    chains.append(chain)                       # the longest chain first
    for controller in ("medium", "high"):
        for f in (SINGLE_FRICTION, TEST_FRICTION):
            chains.append([Job(f"H3 test {controller} {_mu(f)}", DIAGRAM, test_dir(out_dir, controller, f),
                               run_overrides(controller, f, TEST_SEED, jitter=False))])
    for controller, f, i in demos:
        seed = SEED_BASE[controller] + int(round(100 * f)) * 100 + i
        chains.append([Job(f"H3 demo {controller} {_mu(f)} #{i + 1}", DIAGRAM, demo_dir(out_dir, controller, f, i),
                           run_overrides(controller, f, seed, jitter=True))])
    return chains


def run_chain(jobs: list[Job]) -> list[dict]:
    """Run jobs one after the other (one Ray task)."""
    return [run_job(job) for job in jobs]


def _simulate(chains: list[list[Job]], workers: int) -> None:
    total = sum(len(c) for c in chains)
    done = 0
    for i, summaries in cluster.imap_unordered(run_chain, chains, workers):
        chain = chains[i]
        for job, summary in zip(chain, summaries):
            done += 1
            failed = [t for t in summary["trials"] if not t["completed"]]
            if failed:
                raise RuntimeError(f"H3: {job.label} ({job.out_dir}) did not complete: "
                                   f"{failed[0].get('failure', 'unknown failure')}")
        _logger.info(f"  [{done}/{total}] {chain[-1].label}")


def _log(run_dir: Path) -> dict[str, np.ndarray]:
    return results.read_log(Path(run_dir) / "trial_1" / "log.npz")


# ----------------------------------------------------------------------- data
def joint_space_data(log: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """X: positions of joints 1, 2, 4, 6 every 10 ms; U: desired tool position and velocity."""
    rows = slice(None, None, JS_STEP)
    return {"X": log["joint_positions"][rows][:, list(JOINTS)],
            "U": np.hstack([log["desired_pose"][:, :3], log["desired_velocity"][:, :3]])[rows],
            "t": log["t"][rows]}


def task_space_data(log: dict[str, np.ndarray], step: int = 1) -> dict[str, np.ndarray]:
    """X: the measured force F (3) every `step` ms; U: the tool's linear velocity (p(F_{t+1} | F_t, v_t))."""
    rows = slice(None, None, step)
    return {"X": log["measured_force"][rows], "U": log["tool_velocity"][rows, :3], "t": log["t"][rows]}


def contact_times(log: dict[str, np.ndarray]) -> dict[str, float]:
    """When the tool first felt the table (F_z) and the wall (−F_x at the wall), s."""
    scenario = load_scenario(builtin_diagrams()[DIAGRAM])
    wall_box = scenario.obstacles[0]
    touching_x = wall_box.center[0] - wall_box.size[0] / 2 - scenario.tool.size[0] / 2
    f, t = log["measured_force"], log["t"]
    table = np.flatnonzero(f[:, 2] > CONTACT_N)
    wall = np.flatnonzero((-f[:, 0] > CONTACT_N) & (log["tool_pose"][:, 0] > touching_x - 0.01))
    if table.size == 0 or wall.size == 0:
        raise RuntimeError("H3: the run never touched the table and the wall")
    return {"table_s": float(t[table[0]]), "wall_s": float(t[wall[0]])}


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else float("nan")


# ------------------------------------------------------------- baseline fits
def _model(kind: str, settings: Settings):
    from drake_avic.experiments.offline_gp import OfflineHybridGPModel

    if kind not in ("hybrid", "one_gp"):
        raise ValueError(f"model kind must be 'hybrid' or 'one_gp', not {kind!r}")
    return OfflineHybridGPModel(max_modes=10 if kind == "hybrid" else 1, max_points_per_mode=settings.gp_points,
                                guard_C=settings.guard_C, guard_gamma=settings.guard_gamma,
                                amplitude_bounds=GP_AMPLITUDE_BOUNDS, length_scale_bounds=GP_LENGTH_SCALE_BOUNDS,
                                random_state=0)


def fit_and_predict(spec: dict) -> dict:
    """One baseline model: fit on the training runs, predict the test runs (a worker task).

    spec: name, space ("joint" | "task"), kind ("hybrid" | "one_gp"), settings, train
    (run dirs), long_term {label: run dir}, one_step {label: run dir} (task space only).
    """
    settings: Settings = spec["settings"]
    step = int(spec.get("step", 1))
    if spec["space"] == "joint":
        data = joint_space_data
    elif spec["space"] == "task":
        def data(log):
            return task_space_data(log, step)
    else:
        raise ValueError(f"space must be 'joint' or 'task', not {spec['space']!r}")
    train = [data(_log(d)) for d in spec["train"]]
    model = _model(spec["kind"], settings)
    model.set_params(transition_stride=int(spec.get("stride", 1)))
    model.fit(train)
    out = {"name": spec["name"], "n_modes": int(model.n_modes_), "n_demos": len(train),
           "n_transitions": int(len(model.labels_)), "fit_time_s": float(model.fit_time_s_),
           "mode_discovery_time_s": float(model.mode_discovery_time_s_),
           "guard_time_s": float(model.guard_time_s_), "gp_time_s": float(model.gp_time_s_),
           "long_term": {}, "one_step": {}}
    for label, run_dir in spec.get("long_term", {}).items():
        d = data(_log(run_dir))
        mean, var, modes = model.predict_long_term(d["X"][0], d["U"][:-1])
        out["long_term"][label] = {"t": d["t"][1:], "true": d["X"][1:], "mean": mean, "var": var, "modes": modes,
                                   "time_s": float(model.last_prediction_time_s_), "steps": int(len(mean))}
    for label, log_file in spec.get("curve", {}).items():       # H3 over friction: only the numbers
        log = results.read_log(log_file)
        d = data(log)
        mean, var, _ = model.predict_long_term(d["X"][0], d["U"][:-1])
        p = {"t": d["t"][1:], "true": d["X"][1:], "mean": mean, "var": var,
             "time_s": float(model.last_prediction_time_s_), "steps": int(len(mean))}
        out.setdefault("curve", {})[label] = _long_term_row(p, 1, contact_times(log)["wall_s"])
    for label, run_dir in spec.get("one_step", {}).items():
        d = data(_log(run_dir))
        t0 = time.perf_counter()
        pred, var = model.predict_one_step(d["X"][:-1], d["U"][:-1], return_var=True)
        elapsed = time.perf_counter() - t0
        out["one_step"][label] = {"t": d["t"][1:], "true": d["X"][1:], "pred": pred, "var": var,
                                  "time_s": elapsed, "steps": int(len(pred))}
    return out


def _fit_specs(out_dir: Path, settings: Settings, curve_runs: dict[str, Path]) -> list[dict]:
    sets = demo_sets(settings)
    dirs = {name: [demo_dir(out_dir, c, f, i) for c, f, i in s] for name, s in sets.items()}
    medium_tests = {_mu(f): test_dir(out_dir, "medium", f) for f in (SINGLE_FRICTION, TEST_FRICTION)}
    high_tests = {_mu(f): test_dir(out_dir, "high", f) for f in (SINGLE_FRICTION, TEST_FRICTION)}
    _, avic_test = avic_dirs(out_dir, settings)
    specs = []
    for kind in ("hybrid", "one_gp"):
        specs += [
            {"name": f"task_1ms_{kind}", "space": "task", "train": dirs["range"], "stride": TS_STRIDE,
             "one_step": {"avic_mu0.9": avic_test, "medium_mu0.9": test_dir(out_dir, "medium", TEST_FRICTION)}},
            {"name": f"task_range_{kind}", "space": "task", "train": dirs["range"], "step": TS_LONG_TERM_STEP,
             "long_term": medium_tests, "one_step": {"avic_mu0.9": avic_test},
             "curve": curve_runs if kind == "hybrid" else {}},
            {"name": f"joint_range_{kind}", "space": "joint", "train": dirs["range"], "long_term": medium_tests},
            {"name": f"joint_single_{kind}", "space": "joint", "train": dirs["single"], "long_term": medium_tests},
            {"name": f"joint_high_{kind}", "space": "joint", "train": dirs["high"], "long_term": high_tests},
        ]
    for s in specs:
        s.update(kind="hybrid" if s["name"].endswith("_hybrid") else "one_gp", settings=settings)
    return specs


def _fit_all(specs: list[dict], workers: int) -> dict[str, dict]:
    fits: dict[str, dict] = {}
    for _, r in cluster.imap_unordered(fit_and_predict, specs, workers):
        fits[r["name"]] = r
        _logger.info(f"  fitted {r['name']}: {r['n_modes']} mode(s) from {r['n_transitions']} transitions "
              f"in {r['fit_time_s']:.1f} s")
    return fits


# -------------------------------------------------------------------- AVIC
def avic_forward_predictions(log: dict[str, np.ndarray], learned_state: dict | None, scenario,
                             horizon: int = TS_LONG_TERM_STEP) -> dict:
    """AVIC's forward model replayed on a run: update on (S_{t−1}, D_t), then predict D̂_{t+1}.

    Starts from the mode-0 model of `learned_state` (what the run started with), or a new
    model with the scenario's IGMM parameters. Returns D̂ (N, 2) (row t predicts t+1; NaN
    before the first update), F̂ (N, 3) = ‖F̂_{t+1}‖ F_t / ‖F_t‖, the per-tick cost (ns)
    and F̂_rolled: at every `horizon`-th tick k the model as learned so far is rolled on
    `horizon` ticks from S_k (velocities held, as the baseline's step holds v_t); row j
    predicts F at tick (j + 1)·horizon.
    """
    from drake_avic.core.estimators.forward_model import state_features
    from drake_avic.law_factory import make_control_law

    S = state_features(log["tool_velocity"][:, :3], log["tool_velocity"][:, 3:],
                       log["measured_force"], log["measured_torque"])
    law = make_control_law(scenario.controller, "avic")
    learned = law.import_learned_state((learned_state or {}).get("controller_state") or {})
    model = law.model(0, learned)            # mode 0's model as the run started (or a new one)
    D_hat = np.full((len(S), 2), np.nan)
    rolled = np.full(len(S), np.nan)              # row k (every `horizon`-th): ‖F̂_{k+horizon}‖
    tick_ns = np.zeros(len(S), dtype=np.int64)
    for k in range(len(S)):
        t0 = time.perf_counter_ns()
        if k > 0:
            model.update(S[k - 1], S[k, 2:])
        p = model.predict(S[k])
        tick_ns[k] = time.perf_counter_ns() - t0
        if p is None:
            continue
        D_hat[k] = p
        if k % horizon == 0:                      # roll f_fm on, the velocities held at S_k
            s = S[k].copy()
            for _ in range(horizon):
                s[2:] = model.predict(s)
            rolled[k] = s[2]
    F = log["measured_force"]
    norm = np.linalg.norm(F, axis=1)
    direction = np.divide(F, norm[:, None], out=np.zeros_like(F), where=norm[:, None] > 1e-6)
    F_hat = np.nan_to_num(D_hat[:, :1]) * direction
    F_hat_rolled = (np.nan_to_num(rolled)[:, None] * direction)[::horizon][:-1]   # the last one is past the log
    # The logged feed-forward W_pred (made at tick t+1 from S_t, so row t+1 pairs with D̂ row t):
    # ‖F̂‖² = ‖W_pred‖² + ‖force-axis part of F‖² where W_pred is defined.
    W = log["predicted_wrench"][:, :3]
    fa = log["force_axes"] * F
    w_norm = np.linalg.norm(W[1:], axis=1)
    logged_mag = np.sqrt(w_norm**2 + np.sum(fa[:-1] ** 2, axis=1))
    check = (w_norm > 0.5) & np.isfinite(D_hat[:-1, 0])
    agreement = float(np.median(np.abs(logged_mag[check] - D_hat[:-1, 0][check]))) if check.any() else float("nan")
    return {"D_hat": D_hat, "F_hat": F_hat, "F_hat_rolled": F_hat_rolled, "tick_ns": tick_ns,
            "replay_vs_logged_median_N": agreement, "components": model.n_components}


# -------------------------------------------------------------- the numbers
def _long_term_row(p: dict, joint: int, after_s: float) -> dict:
    e = p["mean"][:, joint] - p["true"][:, joint]
    sd = np.sqrt(p["var"][:, joint])
    after = p["t"] >= after_s
    return {"rms": _rms(e), "rms_after_wall": _rms(e[after]), "final_error": float(e[-1]),
            "mean_band_2sd": float(np.mean(2 * sd)), "inside_band": float(np.mean(np.abs(e) <= 2 * sd)),
            "inside_band_after_wall": float(np.mean(np.abs(e[after]) <= 2 * sd[after])),
            "prediction_time_s": p["time_s"], "steps": p["steps"]}


def _numbers(out_dir: Path, settings: Settings, fits: dict, avic: dict, quick: bool) -> dict:
    contacts = {label: contact_times(_log(test_dir(out_dir, c, f)))
                for label, (c, f) in {"medium_mu0.6": ("medium", 0.6), "medium_mu0.9": ("medium", 0.9),
                                      "high_mu0.6": ("high", 0.6), "high_mu0.9": ("high", 0.9)}.items()}
    _, avic_test = avic_dirs(out_dir, settings)
    avic_log = _log(avic_test)
    contacts["avic_mu0.9"] = contact_times(avic_log)
    joint = {}
    for name in ("single", "range", "high"):
        controller = "high" if name == "high" else "medium"
        for kind in ("hybrid", "one_gp"):
            fit = fits[f"joint_{name}_{kind}"]
            for label, p in fit["long_term"].items():
                joint[f"{name}/{kind}/{label}"] = {
                    "training": name, "model": kind, "test": label, "controller": controller,
                    **_long_term_row(p, 0, contacts[f"{controller}_{label}"]["wall_s"])}
    task_lt = {}
    for kind in ("hybrid", "one_gp"):
        for label, p in fits[f"task_range_{kind}"]["long_term"].items():
            task_lt[f"{kind}/{label}"] = {"model": kind, "test": label,
                                          **_long_term_row(p, 1, contacts[f"medium_{label}"]["wall_s"])}
    # One step, F_y at the AVIC run (friction 0.9): every predictor on the same ticks.
    t = avic_log["t"]
    fy_next = avic_log["measured_force"][1:, 1]
    after = t[1:] >= contacts["avic_mu0.9"]["wall_s"]
    predictors = {
        ONE_STEP_BASELINE: fits["task_1ms_hybrid"]["one_step"]["avic_mu0.9"]["pred"][:, 1],
        "baseline (one GP)": fits["task_1ms_one_gp"]["one_step"]["avic_mu0.9"]["pred"][:, 1],
        ONE_STEP_OURS: avic["F_hat"][:-1, 1],
        "AVIC feed-forward W_pred (logged)": -avic_log["predicted_wrench"][1:, 1],
        ONE_STEP_HOLD: avic_log["measured_force"][:-1, 1],
    }
    # the logged feed-forward's row t+1 is the controller's prediction of F_{t+1}; the others' row t
    one_step = {name: {"rms_N": _rms(pred - fy_next), "rms_after_wall_N": _rms((pred - fy_next)[after])}
                for name, pred in predictors.items()}
    change = np.abs(np.diff(avic_log["measured_force"][:, 1]))
    largest = change >= np.quantile(change, 1.0 - LARGEST_CHANGES)
    hold_error2 = np.square(change)
    # The same at the long-term model's step: the baseline given the measured state every 10 ms.
    h = TS_LONG_TERM_STEP
    fy_h = avic_log["measured_force"][h::h, 1]
    after_h = t[h::h] >= contacts["avic_mu0.9"]["wall_s"]
    predictors_h = {
        ONE_STEP_BASELINE: fits["task_range_hybrid"]["one_step"]["avic_mu0.9"]["pred"][:, 1],
        "baseline (one GP)": fits["task_range_one_gp"]["one_step"]["avic_mu0.9"]["pred"][:, 1],
        ONE_STEP_OURS: avic["F_hat_rolled"][:, 1],
        ONE_STEP_HOLD: avic_log["measured_force"][::h, 1][:len(fy_h)],
    }
    one_step_long = {name: {"rms_N": _rms(pred - fy_h), "rms_after_wall_N": _rms((pred - fy_h)[after_h])}
                     for name, pred in predictors_h.items()}
    medium_one = fits["task_1ms_hybrid"]["one_step"]["medium_mu0.9"]
    one_step_medium = {"rms_N": _rms(medium_one["pred"][:, 1] - medium_one["true"][:, 1]),
                       "zero_order_hold_rms_N": _rms(np.diff(_log(test_dir(out_dir, "medium", 0.9))
                                                             ["measured_force"][:, 1]))}
    ticks_us = avic["tick_ns"][1:] / 1e3
    timing = {name: {k: fit[k] for k in ("fit_time_s", "mode_discovery_time_s", "guard_time_s", "gp_time_s",
                                          "n_modes", "n_demos", "n_transitions")}
              for name, fit in sorted(fits.items())}
    for name, fit in fits.items():
        lt = list(fit["long_term"].values())
        if lt:
            timing[name]["long_term_time_s"] = float(np.mean([p["time_s"] for p in lt]))
            timing[name]["long_term_ms_per_step"] = float(np.mean([1e3 * p["time_s"] / p["steps"] for p in lt]))
        if fit["one_step"]:
            p = fit["one_step"]["avic_mu0.9"]
            timing[name]["one_step_us_per_step"] = 1e6 * p["time_s"] / p["steps"]
    summary = results.read_json(avic_test / results.SUMMARY)["trials"][0]
    return {
        "quick": quick,
        "settings": {"frictions": sorted(set(settings.frictions) | {SINGLE_FRICTION}),
                     "demos_per_friction": settings.demos_per_friction, "single_demos": settings.single_demos,
                     "avic_training": list(settings.avic_training), "medium_N_m": MEDIUM_N_M,
                     "high_N_m": HIGH_N_M, "gp_points_per_mode": settings.gp_points},
        "contacts": contacts,
        "joint_long_term": joint,
        "task_long_term": task_lt,
        "one_step": one_step,
        "one_step_hold_error_share_in_largest_changes": float(hold_error2[largest].sum() / hold_error2.sum()),
        "one_step_10ms": one_step_long,
        "one_step_medium_run": one_step_medium,
        "avic": {"tick_median_us": float(np.median(ticks_us)), "tick_p99_us": float(np.percentile(ticks_us, 99)),
                 "learning_total_s": float(avic["tick_ns"].sum() / 1e9), "ticks": int(len(ticks_us) + 1),
                 "components": int(avic["components"]),
                 "replay_vs_logged_median_N": avic["replay_vs_logged_median_N"],
                 "tracking_error_rms_m": summary["tracking_error_rms_m"],
                 "stiffness_mean_N_m": summary["stiffness_mean_N_m"]},
        "timing": timing,
    }


# ------------------------------------------------------------------- figures
def _band(ax, t, mean, sd, colour, label, ls="-"):
    ax.plot(t, mean, color=colour, ls=ls, lw=1.2, label=label)
    ax.fill_between(t, mean - 2 * sd, mean + 2 * sd, color=colour, alpha=0.2, lw=0)


def _plot_joint(fits: dict, panels: list[tuple[str, str]], reference: dict, contacts: dict, path: Path) -> None:
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.4 * len(panels)), squeeze=False)
    for ax, (name, title) in zip(axes[:, 0], panels):
        hybrid = fits[f"{name}_hybrid"]["long_term"]["mu0.9"]
        one = fits[f"{name}_one_gp"]["long_term"]["mu0.9"]
        ref = reference[name]
        ax.plot(ref["t"], ref["true"][:, 0], color="0.6", lw=1, label="true, wall friction 0.6")
        ax.plot(hybrid["t"], hybrid["true"][:, 0], "k", lw=1.6, label="true, wall friction 0.9 (test)")
        _band(ax, hybrid["t"], hybrid["mean"][:, 0], np.sqrt(hybrid["var"][:, 0]), "C0", "baseline, hybrid GP ±2σ")
        _band(ax, one["t"], one["mean"][:, 0], np.sqrt(one["var"][:, 0]), "C2", "one GP (ablation) ±2σ", "--")
        ax.axvline(contacts["wall_s"], color="k", ls=":", lw=1)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("joint 1 position (rad)")
        ax.grid(alpha=0.3)
        lo, hi = np.min(hybrid["true"][:, 0]), np.max(hybrid["true"][:, 0])
        ax.set_ylim(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo))
    axes[0, 0].legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("time (s) — dotted: contact with the wall")
    fig.tight_layout()
    save_figure(fig, path)


def _plot_task_long_term(fits: dict, contacts: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 3.8))
    p = fits["task_range_hybrid"]["long_term"]["mu0.9"]
    one = fits["task_range_one_gp"]["long_term"]["mu0.9"]
    ax.plot(p["t"], p["true"][:, 1], "k", lw=1.2, label="measured F_y, wall friction 0.9")
    _band(ax, p["t"], p["mean"][:, 1], np.sqrt(p["var"][:, 1]), "C0", "baseline, hybrid GP ±2σ")
    _band(ax, one["t"], one["mean"][:, 1], np.sqrt(one["var"][:, 1]), "C2", "one GP (ablation) ±2σ", "--")
    for key in ("table_s", "wall_s"):
        ax.axvline(contacts[key], color="k", ls=":", lw=1)
    ax.set_ylim(np.min(p["true"][:, 1]) - 10, np.max(p["true"][:, 1]) + 10)
    ax.set_xlabel("time (s) — dotted: contact with the table, then the wall")
    ax.set_ylabel("F_y (N)")
    ax.set_title("long-term prediction of the force along the wall (trained on 0.1–0.7, tested on 0.9)", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_one_step(fits: dict, avic: dict, avic_log: dict, contacts: dict, numbers: dict, path: Path) -> None:
    t = avic_log["t"][1:]
    fy = avic_log["measured_force"][1:, 1]
    base = fits["task_1ms_hybrid"]["one_step"]["avic_mu0.9"]["pred"][:, 1]
    ours = avic["F_hat"][:-1, 1]
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for a, pred, name, colour, key in ((ax[0], base, "(a) baseline (hybrid GP, trained on 0.1–0.7), one step",
                                        "C0", "baseline (hybrid GP)"),
                                       (ax[1], ours, "(b) AVIC forward model, learned online", "C3",
                                        "AVIC forward model (online)")):
        a.plot(t, fy, "k", lw=1.4, label="measured F_y")
        a.plot(t, pred, color=colour, lw=0.9, label=f"predicted F_y (RMS {numbers['one_step'][key]['rms_N']:.3f} N)")
        a.axvline(contacts["wall_s"], color="k", ls=":", lw=1)
        a.set_title(name, fontsize=10)
        a.set_ylabel("F_y (N)")
        a.legend(fontsize=8, loc="lower left")
        a.grid(alpha=0.3)
    ax[1].set_xlabel("time (s) — AVIC run at wall friction 0.9; dotted: contact with the wall")
    fig.tight_layout()
    save_figure(fig, path)


def _plot_task(out_dir: Path, path: Path) -> None:
    scenario = load_scenario(builtin_diagrams()[DIAGRAM])
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    table = scenario.table
    wall = scenario.obstacles[0]
    a = ax[0]
    a.add_patch(plt.Rectangle((table.center[0] - table.size[0] / 2, table.center[1] - table.size[1] / 2),
                              table.size[0], table.size[1], color="0.9", label="table"))
    a.add_patch(plt.Rectangle((wall.center[0] - wall.size[0] / 2, wall.center[1] - wall.size[1] / 2),
                              wall.size[0], wall.size[1], color="C3", alpha=0.7, label="wall (friction varied)"))
    waypoints = np.array([scenario.plan.start] + [s.to for s in scenario.plan.segments])
    a.plot(waypoints[:, 0], waypoints[:, 1], "k--", lw=1, label="plan (tool centre)")
    for f, colour in ((SINGLE_FRICTION, "C0"), (TEST_FRICTION, "C1")):
        log = _log(test_dir(out_dir, "medium", f))
        a.plot(log["tool_pose"][:, 0], log["tool_pose"][:, 1], color=colour, lw=1.5,
               label=f"tool, medium stiffness, wall friction {f:g}")
    a.set_xlim(0.35, 0.75)
    a.set_ylim(-0.25, 0.3)
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title("top view", fontsize=10)
    a.legend(fontsize=7, loc="upper left")
    b = ax[1]
    for f, colour in ((SINGLE_FRICTION, "C0"), (TEST_FRICTION, "C1")):
        log = _log(test_dir(out_dir, "medium", f))
        b.plot(log["t"], -log["measured_force"][:, 1], color=colour, lw=1, label=f"friction force (−F_y), {f:g}")
        b.plot(log["t"], log["measured_force"][:, 2], color=colour, lw=1, ls=":", label=f"table normal F_z, {f:g}")
    b.set_xlabel("time (s)")
    b.set_ylabel("force on the tool (N)")
    b.set_title("down to the table, into the wall, along the wall", fontsize=10)
    b.legend(fontsize=7)
    b.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _save_predictions(path: Path, fits: dict, avic: dict) -> None:
    arrays = {}
    for name, fit in fits.items():
        for group in ("long_term", "one_step"):
            for label, p in fit[group].items():
                for key, value in p.items():
                    if isinstance(value, np.ndarray):
                        arrays[f"{name}/{group}/{label}/{key}"] = value
    for key in ("D_hat", "F_hat", "F_hat_rolled", "tick_ns"):
        arrays[f"avic/{key}"] = avic[key]
    results.write_log(path, arrays)


# ----------------------------------------------------------------------- run
def run(out_dir: Path, quick: bool = False, workers: int = 2) -> dict:
    """Run H3 into out_dir; returns the numbers (also in h3.json, h3.md, figures, predictions.npz)."""
    out_dir = Path(out_dir)
    settings = QUICK if quick else FULL
    chains = _tasks(out_dir, settings)
    _logger.info(f"H3: {sum(len(c) for c in chains)} runs of {DIAGRAM} (demonstrations, tests, AVIC)")
    _simulate(chains, workers)
    curve_spec = _run_curve(out_dir / "curve", settings, workers)
    _logger.info("H3: fitting the offline baseline (Khader et al. 2020)")
    curve_runs = h3_curve.constant_stiffness_runs(out_dir / "curve", curve_spec)
    fits = _fit_all(_fit_specs(out_dir, settings, curve_runs), workers)
    scenario = load_scenario(builtin_diagrams()[DIAGRAM])
    train, test = avic_dirs(out_dir, settings)
    avic_log = _log(test)
    avic = avic_forward_predictions(avic_log, results.read_json(train[-1] / results.LEARNED_STATE), scenario)
    numbers = _numbers(out_dir, settings, fits, avic, quick)
    frictions = numbers["settings"]["frictions"]
    numbers["curve"] = h3_curve.numbers(out_dir / "curve", curve_spec, fits["task_range_hybrid"]["curve"],
                                        (min(frictions), max(frictions)))
    save_figure(h3_curve.figure(numbers["curve"], "H3 over wall friction"), out_dir / "h3-friction.png")
    reference = {name: fits[f"joint_{name}_hybrid"]["long_term"]["mu0.6"] for name in ("single", "range", "high")}
    c = numbers["contacts"]
    _plot_joint(fits, [("joint_single", "(a) trained with wall friction 0.6, tested with 0.9 (fig:shahbaz-js-1)"),
                       ("joint_range", "(b) trained with wall friction 0.1–0.7, tested with 0.9 (fig:shahbaz-js-2)")],
                {"joint_single": reference["single"], "joint_range": reference["range"]}, c["medium_mu0.9"],
                out_dir / "shahbaz-js-1and2.png")
    _plot_joint(fits, [("joint_high", "high-stiffness controller: trained on 0.1–0.7, tested on 0.9")],
                {"joint_high": reference["high"]}, c["high_mu0.9"], out_dir / "shahbaz-js-3.png")
    _plot_task_long_term(fits, c["medium_mu0.9"], out_dir / "shahbaz-ts-lt.png")
    _plot_one_step(fits, avic, avic_log, c["avic_mu0.9"], numbers, out_dir / "shahbaz-ts-st-compare.png")
    _plot_task(out_dir, out_dir / "pb-shahbaz-task.png")
    _save_predictions(out_dir / "predictions.npz", fits, avic)
    results.write_json(out_dir / "h3.json", numbers)
    results.write_text(out_dir / "h3.md", markdown(numbers))
    return numbers


def _run_curve(curve_dir: Path, settings: Settings, workers: int) -> sweep.SweepSpec:
    """H3 over wall friction: AVIC and the medium constant stiffness, one sweep (`h3_curve`)."""
    path = builtin_diagrams()[DIAGRAM]
    spec = h3_curve.plan(Path(path).read_text(), str(path), settings.curve,
                         [f"sensor.force_noise_std={FORCE_NOISE_N:g}"], controller_overrides("medium"))
    _logger.info(f"H3 over friction: {len(spec.cells)} runs of {DIAGRAM} (sweep in {curve_dir})")
    rows = sweep.run_sweep(curve_dir, spec, workers)
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"H3 over friction: cell {bad[0]['cell']} ({curve_dir}) is {bad[0]['status']}: "
                           f"{bad[0]['error']}")
    return spec


# ------------------------------------------------------------ targets, report


def targets(numbers: dict) -> list[tuple[str, bool, str]]:
    """The issue's H3 targets, over wall friction (`h3_curve.targets`): (target, met, the numbers).
    The earlier one-step target is withdrawn (both models sit on the zero-order hold: the
    one-step tables show it)."""
    return h3_curve.targets(numbers["curve"])


def claims(numbers: dict) -> list[tuple[str, bool, str]]:
    """The paper's qualitative H3 claims, checked on the hybrid baseline's numbers."""
    j = numbers["joint_long_term"]
    single06, single09 = j["single/hybrid/mu0.6"], j["single/hybrid/mu0.9"]
    range09, high09 = j["range/hybrid/mu0.9"], j["high/hybrid/mu0.9"]
    ts = numbers["task_long_term"]["hybrid/mu0.9"]
    return [
        ("trained on 0.6: joint 1 predicted worse at the unseen 0.9 than at 0.6",
         single09["rms"] > single06["rms"], f"RMS {1e3 * single09['rms']:.1f} vs {1e3 * single06['rms']:.1f} mrad"),
        ("trained on 0.6: at 0.9 the true joint 1 lags the prediction more than at 0.6",
         single09["final_error"] > max(single06["final_error"], 0.0),
         f"final error {1e3 * single09['final_error']:+.1f} vs {1e3 * single06['final_error']:+.1f} mrad"),
        ("trained on 0.1–0.7: a wider band than trained on 0.6",
         range09["mean_band_2sd"] > single09["mean_band_2sd"],
         f"mean ±2σ {1e3 * range09['mean_band_2sd']:.1f} vs {1e3 * single09['mean_band_2sd']:.1f} mrad"),
        ("high stiffness: more accurate joint-1 prediction at 0.9 than medium stiffness",
         high09["rms"] < range09["rms"], f"RMS {1e3 * high09['rms']:.1f} vs {1e3 * range09['rms']:.1f} mrad"),
        ("task space, long term: after the wall contact the measured F_y mostly leaves the ±2σ band",
         ts["inside_band_after_wall"] < 0.5, f"{100 * ts['inside_band_after_wall']:.0f} % inside"),
    ]


def markdown(numbers: dict) -> str:
    """h3.md: the tables and figures of one run (every number from numbers)."""
    s = numbers["settings"]
    rows = []
    labels = {"single": "0.6", "range": "0.1–0.7", "high": "0.1–0.7"}
    for key, r in numbers["joint_long_term"].items():
        stiffness = s["medium_N_m"] if r["controller"] == "medium" else s["high_N_m"]
        rows.append([labels[r["training"]], f"{r['controller']} ({stiffness:g} N/m)",
                     r["test"].replace("mu", ""), "hybrid GP" if r["model"] == "hybrid" else "one GP",
                     1e3 * r["rms"], 1e3 * r["rms_after_wall"], 1e3 * r["final_error"], 1e3 * r["mean_band_2sd"],
                     f"{100 * r['inside_band']:.0f} %"])
    ts_rows = [["hybrid GP" if r["model"] == "hybrid" else "one GP", r["test"].replace("mu", ""), r["rms"],
                r["rms_after_wall"], r["mean_band_2sd"], f"{100 * r['inside_band_after_wall']:.0f} %"]
               for r in numbers["task_long_term"].values()]
    os_rows = [[name, r["rms_N"], r["rms_after_wall_N"]] for name, r in numbers["one_step"].items()]
    os_rows_10 = [[name, r["rms_N"], r["rms_after_wall_N"]] for name, r in numbers["one_step_10ms"].items()]
    timing_rows = []
    for name, r in numbers["timing"].items():
        timing_rows.append([name, r["n_demos"], r["n_transitions"], r["n_modes"], r["fit_time_s"],
                            r["mode_discovery_time_s"], r["guard_time_s"], r["gp_time_s"],
                            r.get("long_term_time_s", "—"), r.get("long_term_ms_per_step", "—"),
                            f"{r['one_step_us_per_step']:.0f}" if "one_step_us_per_step" in r else "—"])
    a = numbers["avic"]
    total_fit = sum(r["fit_time_s"] for r in numbers["timing"].values())
    lines = [
        "## H3: offline hybrid models against online learning", "",
        f"Scene `{DIAGRAM}`; training frictions {', '.join(f'{f:g}' for f in s['frictions'])} "
        f"({s['demos_per_friction']} demonstration(s) each, {s['single_demos']} at 0.6 for “trained on 0.6”); "
        f"medium stiffness {s['medium_N_m']:g} N/m, high {s['high_N_m']:g} N/m; AVIC trained on "
        f"{', '.join(f'{f:g}' for f in s['avic_training'])} before its test at 0.9."
        + (" **Quick run** (fewer demonstrations and frictions)." if numbers["quick"] else ""), "",
        "![](pb-shahbaz-task.png)", "",
        "Long-term prediction of joint 1 (mrad; error = predicted − true, so > 0: the true joint lags):", "",
        markdown_table(["trained on", "controller", "tested on", "model", "RMS", "RMS after wall", "final error",
                        "mean ±2σ", "inside ±2σ"], rows), "",
        "![](shahbaz-js-1and2.png)", "", "![](shahbaz-js-3.png)", "",
        "Long-term prediction of F_y, task space p(F_{t+1} | F_t, v_t), trained on 0.1–0.7 (N):", "",
        markdown_table(["model", "tested on", "RMS", "RMS after wall", "mean ±2σ", "inside ±2σ after wall"], ts_rows), "",
        "![](shahbaz-ts-lt.png)", "",
        "One-step prediction of F_y on the AVIC run at wall friction 0.9, every 1 ms tick (N):", "",
        markdown_table(["predictor", "RMS", "RMS after wall contact"], os_rows), "",
        f"{100 * numbers['one_step_hold_error_share_in_largest_changes']:.0f} % of the zero-order hold's squared "
        f"error is in the {100 * LARGEST_CHANGES:.0f} % of ticks with the largest change of F_y (the impacts, "
        "the stop). The same at the long-term model's 10 ms step (the baseline given the measured state every "
        "10 ms; AVIC's model rolled on 10 ticks from the measured state, velocities held) (N):", "",
        markdown_table(["predictor", "RMS", "RMS after wall contact"], os_rows_10), "",
        f"On the medium-stiffness test run at 0.9 the baseline's one-step RMS is "
        f"{numbers['one_step_medium_run']['rms_N']:.3f} N (zero-order hold "
        f"{numbers['one_step_medium_run']['zero_order_hold_rms_N']:.3f} N). The AVIC forward model replayed on the "
        f"run agrees with the run's logged feed-forward to {a['replay_vs_logged_median_N']:.4f} N (median); "
        f"AVIC tracked with {1e3 * a['tracking_error_rms_m']:.2f} mm RMS at a mean Kp of {a['stiffness_mean_N_m']:.0f} N/m.", "",
        "![](shahbaz-ts-st-compare.png)", "",
        "Cost: the baseline's training and prediction (one process each, one BLAS thread) beside AVIC's "
        "forward model (update + prediction, per 1 ms tick):", "",
        markdown_table(["model", "demos", "transitions", "modes", "fit (s)", "modes (s)", "guards (s)", "GPs (s)",
                        "long-term (s)", "ms/step", "one step (µs)"], timing_rows), "",
        f"All baseline fits: {total_fit:.1f} s. AVIC's forward model: {a['tick_median_us']:.0f} µs per tick "
        f"(median; p99 {a['tick_p99_us']:.0f} µs), {a['learning_total_s']:.2f} s over the {a['ticks']} ticks of its "
        f"test run, {a['components']} mixture components at the end. The paper: ≈ 55 min of training and ≈ 20 min "
        "of prediction for 40 trials on 8 cores.", "",
    ]
    lines += h3_curve.markdown(numbers["curve"])
    lines += ["The paper's claims, on the hybrid baseline:", ""]
    lines += [f"- {'✅' if ok else '❌'} {name}: {detail}" for name, ok, detail in claims(numbers)]
    lines += ["", "Targets:", ""]
    lines += [f"- {'✅' if ok else '❌'} {name}: {detail}" for name, ok, detail in targets(numbers)]
    return "\n".join(lines) + "\n"
