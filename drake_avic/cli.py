"""The `drake-avic` command: run scenarios, list the built-in diagrams.

Exit codes (design.md, "Results"): 0 success, 1 a trial failed (the summary
still holds every finished trial), 2 bad input (one line, no traceback).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from drake_avic.experiments.registry import EXPERIMENTS
from drake_avic.io.resources import builtin_diagrams, resolve_scenario_path
from drake_avic.config import CONTROLLER_KINDS, ScenarioError, load_scenario



def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drake-avic", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate trials of a scenario and write results")
    run.add_argument("scenario", help="a scenario YAML file, or the name of a built-in diagram")
    run.add_argument("--trials", type=int, help="number of trials (default: the scenario's)")
    run.add_argument("--controller", choices=CONTROLLER_KINDS, help="controller kind")
    run.add_argument("--out", type=Path, help="output folder (default: results; not with --resume)")
    run.add_argument("--resume", type=Path, metavar="DIR",
                     help="continue the trials in DIR from its learned_state.json (writes into DIR)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                     help="override a scenario field, e.g. --set surfaces[1].friction=0.3")
    run.add_argument("--meshcat", action="store_true", help="show the simulation live in Meshcat")
    run.add_argument("--record-html", action="store_true", help="write a self-contained replay.html")
    run.add_argument("--robot", choices=("sim", "lcm"), default="sim",
                     help="sim: the simulated world (default); lcm: an iiwa over Drake's LCM driver interface "
                          "(docs/hardware.md)")
    run.add_argument("--lcm-url", metavar="URL", help="with --robot lcm: the LCM URL (default: LCM's own; "
                                                      "memq:// with --sim-robot)")
    run.add_argument("--sim-robot", action="store_true",
                     help="with --robot lcm: the simulated arm behind the messages, in this process")
    run.add_argument("--dry-run", action="store_true",
                     help="with --robot lcm: run the whole stack against the incoming status, publish zero torques")
    sub.add_parser("list", help="list the built-in diagrams")
    rep = sub.add_parser("reproduce", help="reproduce an experiment of the paper (figures, tables)")
    rep.add_argument("experiment", choices=EXPERIMENTS + ("all",),
                     help="which hypothesis; all: every one and report.md / report.html")
    rep.add_argument("--out", type=Path, help="output folder (default: results/EXPERIMENT; all: results)")
    rep.add_argument("--quick", action="store_true", help="a shortened run (minutes, for CI)")
    return p


def _fail(message: str) -> int:
    print(f"drake-avic: error: {message}", file=sys.stderr)
    return 2


def _out_problem(out: Path) -> str | None:
    """Why results cannot be written into `out`, or None (nothing is created here)."""
    existing = next(p for p in (out, *out.absolute().parents) if p.exists())
    if not existing.is_dir():
        return f"--out {out}: {existing} exists and is not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"--out {out}: cannot write in {existing}"
    return None


def _list() -> int:
    for name, path in builtin_diagrams().items():
        first = next((ln[1:].strip() for ln in path.read_text().splitlines() if ln.startswith("#")), "")
        print(f"{name:20s} {first}")
    return 0


def _run(args: argparse.Namespace) -> int:
    # Imported here so that `drake-avic list` and bad input answer fast.
    from drake_avic.runner import RunOptions, run_trials
    from drake_avic.config import check_plan_reachable

    if args.trials is not None and args.trials < 1:
        return _fail(f"--trials: must be >= 1, got {args.trials}")
    if args.resume is not None and args.out is not None:
        return _fail(f"--out and --resume: give one (--resume {args.resume} writes into {args.resume})")
    path = resolve_scenario_path(args.scenario)
    scenario = load_scenario(path, args.overrides)
    check_plan_reachable(scenario, str(path))
    out = args.resume or args.out or Path("results")
    if args.resume is None and (problem := _out_problem(out)):
        return _fail(problem)
    if args.robot == "lcm":
        return _run_lcm(args, scenario, out, path)
    if args.lcm_url or args.sim_robot or args.dry_run:
        return _fail("--lcm-url, --sim-robot and --dry-run go with --robot lcm")
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat
        meshcat = Meshcat()
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    summary = run_trials(scenario, out, RunOptions(
        trials=args.trials, controller_kind=args.controller, resume=args.resume is not None,
        meshcat=meshcat, record_html=args.record_html), source=str(path))
    for t in summary["trials"]:
        status = "ok" if t["completed"] else f"FAILED: {t.get('failure', '')}"
        print(f"trial {t['trial']}: {status}; tracking rms {1e3 * t['tracking_error_rms_m']:.2f} mm, "
              f"peak force {t['peak_force_N']:.1f} N, real-time factor {t['real_time_factor']:.2f}")
        impacts = [f"{c['name']} {c['impact_force_N']:.1f} N" for c in t["contacts"]
                   if c["kind"] == "collision" and not c["recontact"]]
        if impacts:
            print(f"  task {t['duration_s']:.2f} s ({t['time_in_transition_s']:.2f} s in transition); "
                  f"impacts: {', '.join(impacts)}")
    print(f"results in {out}/ (summary.json, trial_K/log.npz, figures)")
    return 0 if all(t["completed"] for t in summary["trials"]) else 1


def _run_lcm(args: argparse.Namespace, scenario, out: Path, path: Path) -> int:
    """`run --robot lcm`: one trial over the LCM iiwa interface (drake_avic.hardware.run_lcm)."""
    from drake_avic.hardware import StartError, run_lcm

    if args.trials not in (None, 1) or args.resume is not None or args.meshcat or args.record_html:
        return _fail("--robot lcm runs one trial: not with --trials, --resume, --meshcat or --record-html")
    try:
        summary = run_lcm(scenario, out, lcm_url=args.lcm_url, sim_robot=args.sim_robot, dry_run=args.dry_run,
                          controller_kind=args.controller, source=str(path))
    except StartError as exc:
        print(f"drake-avic: {exc}", file=sys.stderr)
        return 1
    t = summary["trials"][0]
    status = "ok" if t["completed"] else f"STOPPED: {t.get('failure', '')}"
    print(f"lcm trial: {status}; tracking rms {1e3 * t['tracking_error_rms_m']:.2f} mm, "
          f"peak force {t['peak_force_N']:.1f} N, real-time factor {t['real_time_factor']:.2f}")
    print(f"results in {out}/ (summary.json, trial_1/log.npz, figures)")
    return 0 if t["completed"] else 1


def _reproduce(args: argparse.Namespace) -> int:
    import importlib

    if args.experiment == "all":
        from drake_avic.experiments import report

        summary = report.run_all(args.out or Path("results"), quick=args.quick)
        return 1 if any(e["status"] != "ok" for e in summary["experiments"]) else 0
    experiment = importlib.import_module(f"drake_avic.experiments.{args.experiment}")
    out = args.out or Path("results") / args.experiment
    numbers = experiment.run(out, quick=args.quick)
    for name, ok, detail in experiment.targets(numbers):
        print(f"{'met ' if ok else 'MISS'} {name}: {detail}")
    print(f"report: {out / (args.experiment + '.md')}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from drake_avic.runner import ResumeError

    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            return _list()
        if args.command == "reproduce":
            return _reproduce(args)
        return _run(args)
    except (ScenarioError, ResumeError) as exc:
        return _fail(str(exc))


if __name__ == "__main__":
    sys.exit(main())
