"""The `drake-avic` command: run scenarios, list the built-in diagrams, export logs.

Exit codes (docs/formats.md, "Results"): 0 success, 1 a trial failed (the summary
still holds every finished trial), 2 bad input (one line, no traceback), 3 every trial
completed but one or more did not succeed (a criterion of the scenario's `success` missed).

Only the standard library, tqdm and the light registries are imported here, so that `--help`
and bad arguments answer at once; each command imports Drake and the rest when it runs.

Messages go to stderr through the `drake_avic` loggers (INFO by default, `-q` warnings only,
`-v` debug); stdout holds only what a user or a script reads back: `list`, the paths `export`
writes, `reproduce`'s targets and report.
"""
from __future__ import annotations

import argparse
import difflib
import logging
import os
import re
import shutil
import signal
import sys
import tempfile
import textwrap
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Sequence

from drake_avic.experiments.registry import EXPERIMENTS
from drake_avic.io import ownership
from drake_avic.io.progress import configure_logging
from drake_avic.io.resources import builtin_diagrams, resolve_scenario_path

_logger = logging.getLogger("drake_avic.cli")     # also as __main__ (python -m drake_avic.cli)

# LaTeX labels the diagrams' comments cite, as in "(fig:collision_task_setup)".
_LATEX_LABEL = re.compile(r"\s*\((?:(?:fig|tab|sec|eq|alg):[\w-]+(?:,\s*)?)+\)")


def _folder(text: str) -> Path | str:
    """A folder argument: a Path, or '' kept as '' for `main` to refuse (Path('') is the current folder)."""
    return Path(text) if text.strip() else ""


def _add_verbosity(parser: argparse.ArgumentParser, default) -> None:
    """-v/-q, before the command or after it (a command's own copy leaves the first one's value
    alone unless given: `default` argparse.SUPPRESS)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", dest="verbosity", action="store_const", const=1, default=default,
                       help="also debug messages")
    group.add_argument("-q", "--quiet", dest="verbosity", action="store_const", const=-1, default=default,
                       help="only warnings and errors: no progress, no per-trial lines")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drake-avic", description=__doc__.splitlines()[0])
    _add_verbosity(p, 0)
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate trials of a scenario and write results")
    run.add_argument("scenario", help="a scenario YAML file, or the name of a built-in diagram (drake-avic list)")
    run.add_argument("--trials", type=int, help="number of trials (default: the scenario's)")
    run.add_argument("--controller", help="controller kind (default: the scenario's; drake-avic list shows them)")
    run.add_argument("--out", type=_folder, help="output folder, new or empty (default: results; not with --resume)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the run in the --out folder (only the files its .drake-avic marker lists; "
                          "kept until the new trial 1 is committed)")
    run.add_argument("--resume", type=_folder, metavar="DIR",
                     help="continue the trials in DIR from its learned_state.json (writes into DIR)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                     help="override a scenario field, e.g. --set surfaces[1].friction=0.3")
    run.add_argument("--force", action="store_true",
                     help="run even when the run is estimated to need more simulation steps than the limit "
                          "(resolved.MAX_RUN_STEPS)")
    run.add_argument("--meshcat", action="store_true",
                     help="show the simulation live in Meshcat; the server stays up after the run until Enter")
    run.add_argument("--meshcat-port", type=int, metavar="PORT",
                     help="Meshcat's port: 1024..65535, or 0 for any free one (default: the first free one from 7000)")
    run.add_argument("--meshcat-host", default="127.0.0.1", metavar="HOST",
                     help="the address Meshcat listens on (default 127.0.0.1: this machine only; "
                          "0.0.0.0 or * for every interface, with a warning)")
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
    listing = sub.add_parser("list", help="list the built-in diagrams and the controller kinds")
    exp = sub.add_parser("export", help="convert a run's trial logs (trial_K/log.npz) for other tools")
    exp.add_argument("run_dir", type=_folder, metavar="RUN_DIR", help="a run's output folder")
    exp.add_argument("--mcap", action="store_true",
                     help="write trial_K/log.mcap (JSON-schema channels, one per signal) for Foxglove")
    sw = sub.add_parser("sweep", help="run a scenario over a grid of fields, controllers and seeds on Ray")
    sw.add_argument("scenario", nargs="?", help="a scenario YAML file or a built-in diagram (not with --resume)")
    sw.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2,...",
                    help="sweep a field over values (as --set), e.g. --grid surfaces[1].friction=0.2,0.4")
    sw.add_argument("--random", action="append", default=[], metavar="FIELD=LOW:HIGH",
                    help="draw a field uniformly in [LOW, HIGH], --samples times (the random fields jointly)")
    sw.add_argument("--samples", type=int, default=0, metavar="N", help="how many random draws")
    sw.add_argument("--seeds", type=int, default=1, metavar="N", help="seeds per cell: the scenario's seed + 0..N-1")
    sw.add_argument("--trials", type=int, metavar="K", help="learning trials per cell (default: the scenario's)")
    sw.add_argument("--controller", help="controller kind(s), comma-separated (default: the scenario's)")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a scenario field in every cell")
    sw.add_argument("--workers", type=int, metavar="N", help="CPUs of the local Ray cluster (default: the cores)")
    sw.add_argument("--address", metavar="ADDR", help="run on an existing Ray cluster (e.g. 127.0.0.1:6379)")
    sw.add_argument("--out", type=_folder, help="output folder, new or empty (default: results/sweep)")
    sw.add_argument("--resume", type=_folder, metavar="DIR", help="run the cells of the sweep in DIR not complete yet")
    sw.add_argument("--plot", action="store_true", help="draw DIR/sweep.png at the end")
    plot = sub.add_parser("plot", help="draw a sweep's figure (SWEEP_DIR/sweep.png)")
    plot.add_argument("sweep_dir", type=_folder, metavar="SWEEP_DIR", help="a sweep's output folder")
    rep = sub.add_parser("reproduce", help="reproduce an experiment of the paper (figures, tables)")
    rep.add_argument("experiment", choices=EXPERIMENTS + ("all",),
                     help="which hypothesis; all: every one and report.md / report.html")
    rep.add_argument("--out", type=_folder, help="output folder (default: results/EXPERIMENT; all: results)")
    rep.add_argument("--quick", action="store_true", help="a shortened run (minutes, for CI)")
    rep.add_argument("--workers", type=int, metavar="N", help="CPUs of the local Ray cluster (default: the cores)")
    rep.add_argument("--address", metavar="ADDR", help="run on an existing Ray cluster (e.g. 127.0.0.1:6379)")
    for command in (run, listing, exp, sw, plot, rep):
        _add_verbosity(command, argparse.SUPPRESS)
    return p


def _fail(message: str) -> int:
    _logger.error(message)
    return 2


def _did_you_mean(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f"did you mean {close[0]}? " if close else ""


def _unknown_scenario(name: str) -> str:
    builtin = list(builtin_diagrams())
    return (f"{name}: no such file or built-in diagram; {_did_you_mean(Path(name).stem, builtin)}"
            f"built-in: {', '.join(builtin)}")


def _locked_problem(folder: Path, option: str) -> str | None:
    """Whether another run holds `folder`'s lock (told at once, naming its pid), or None."""
    if folder.is_dir() and (pid := ownership.lock_holder(folder)) is not None:
        return ownership.held_message(f"{option} {folder}", pid)
    return None


def _out_problem(out: Path, overwrite: bool = False) -> str | None:
    """Why results cannot be written into `out`, or None (nothing is created or cleared here).
    A folder another run holds is refused at once. A non-empty `out` (its lock file aside) is
    refused unless `overwrite`, and even then unless it carries our marker (ownership: only the
    files it lists are replaced) and is not the current folder, an ancestor of it, home or root."""
    existing = next(p for p in (out, *out.absolute().parents) if p.exists())
    if not existing.is_dir():
        return f"--out {out}: {existing} exists and is not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"--out {out}: cannot write in {existing}"
    if existing != out or not any(p.name != ownership.LOCK for p in out.iterdir()):
        return _locked_problem(out, "--out") if existing == out else None
    if problem := _locked_problem(out, "--out"):
        return problem
    if not overwrite:
        return f"--out {out}: not empty; give --overwrite to replace it, or --resume {out} to add trials"
    resolved, cwd = out.resolve(), Path.cwd().resolve()
    if resolved in (Path.home().resolve(), Path(resolved.anchor)) or cwd == resolved or resolved in cwd.parents:
        return f"--out {out}: --overwrite will not clear {resolved} (the current folder, one above it, home or root)"
    return ownership.overwrite_problem(out, f"--out {out}")


def _description(path: Path) -> str:
    """The first sentence of a diagram's leading comment, without its LaTeX labels."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].strip())
    text = _LATEX_LABEL.sub("", " ".join(lines))
    first = re.split(r"(?<=[.!?])\s+(?=[A-Z])", text.strip(), maxsplit=1)[0]
    return first[:1].upper() + first[1:]


def _list() -> int:
    from drake_avic.core.laws.registry import law_kinds

    width = shutil.get_terminal_size((100, 24)).columns
    for name, path in builtin_diagrams().items():
        print(textwrap.fill(_description(path), width=max(width, 60), initial_indent=f"{name:18s}",
                            subsequent_indent=" " * 18))
    print(f"\ncontroller kinds (--controller): {' '.join(law_kinds())}")
    return 0


def _export(args: argparse.Namespace) -> int:
    if not args.mcap:
        return _fail("export: give the format to write (--mcap)")
    if not args.run_dir.is_dir():
        return _fail(f"export {args.run_dir}: no such folder")
    from drake_avic.io.mcap_export import export_run

    written = export_run(args.run_dir)
    if not written:
        return _fail(f"export {args.run_dir}: no trial_K/log.npz there")
    ownership.note_written(args.run_dir, written)     # a marked run's: --overwrite replaces them with it
    for path in written:
        print(path)
    return 0


def _keep_meshcat_alive(meshcat) -> None:
    """Keep the live view (and its last trial's recording) until Enter or Ctrl-C."""
    # A prompt, not a log line: it shows even with -q, since the process waits for the user.
    print(f"Meshcat still at {meshcat.web_url()}; press Enter (or Ctrl-C) to quit", file=sys.stderr)
    try:
        input()
    except (EOFError, KeyboardInterrupt):      # no terminal on stdin, or Ctrl-C: quit now
        pass


def _run(args: argparse.Namespace) -> int:
    if args.trials is not None and args.trials < 1:
        return _fail(f"--trials: must be >= 1, got {args.trials}")
    if args.resume is not None and args.out is not None:
        return _fail(f"--out and --resume: give one (--resume {args.resume} writes into {args.resume})")
    if args.resume is not None and args.overwrite:
        return _fail(f"--overwrite and --resume: give one (--resume {args.resume} adds trials to it)")
    path = resolve_scenario_path(args.scenario)     # the input first: an --out problem is moot without it
    if not path.exists():
        return _fail(_unknown_scenario(args.scenario))
    out = args.resume or args.out or Path("results")
    if args.resume is None and (problem := _out_problem(out, args.overwrite)):
        return _fail(problem)
    if args.resume is not None and (problem := _locked_problem(out, "--resume")):
        return _fail(problem)
    # Imported here so that `--help`, `list` and bad arguments answer fast.
    from drake_avic.io.replay import MeshcatError, frame_task, make_meshcat, meshcat_problem
    if (args.meshcat or args.record_html) and (problem := meshcat_problem(args.meshcat_port, args.meshcat_host)):
        return _fail(problem)       # before anything is simulated or written
    from drake_avic.config import load_scenario
    from drake_avic.core.laws.registry import law_kinds

    kinds = law_kinds()
    if args.controller is not None and args.controller not in kinds:
        return _fail(f"--controller {args.controller}: unknown; {_did_you_mean(args.controller, kinds)}"
                     f"kinds: {', '.join(kinds)}")
    from drake_avic.runner import RunOptions, run_trials
    from drake_avic.resolved import resolve

    scenario = load_scenario(path, args.overrides)
    if args.robot != "lcm" and (args.lcm_url or args.sim_robot or args.dry_run):
        return _fail("--lcm-url, --sim-robot and --dry-run go with --robot lcm")
    resolved = resolve(scenario, controller_kind=args.controller, source=str(path), check_reach=True)
    if args.robot == "sim" and not args.force:
        resolved.check_run_size(args.trials or scenario.trials)
    if args.robot == "lcm":
        return _run_lcm(args, resolved, out)
    meshcat = None
    if args.meshcat or args.record_html:
        # Only a live view announces its server; a recording's is quiet and gone at the end.
        try:
            meshcat = make_meshcat(args.meshcat_port, quiet=not args.meshcat, host=args.meshcat_host)
        except MeshcatError as exc:
            return _fail(str(exc))
        frame_task(meshcat, scenario.plan)
        if args.meshcat:
            _logger.info(f"Meshcat: {meshcat.web_url()}")
    # The runner tells each trial as it finishes (and its progress, unless -q).
    summary = run_trials(resolved, out, RunOptions(
        trials=args.trials, resume=args.resume is not None, overwrite=args.overwrite,
        meshcat=meshcat, record_html=args.record_html, progress=args.verbosity >= 0))
    _logger.info(f"results in {out}/ (summary.json, trial_K/log.npz, figures)")
    if args.meshcat:
        _keep_meshcat_alive(meshcat)
    return _exit_code(summary["trials"])


def _exit_code(trials: Sequence[dict]) -> int:
    """1 if a trial did not complete; 3 (told in one line) if every trial completed but one or more
    did not succeed; else 0. A trial of a summary written before `succeeded` existed counts as
    its `completed`."""
    if not all(t["completed"] for t in trials):
        return 1
    missed = [t for t in trials if not t.get("succeeded", True)]
    for t in missed:
        _logger.warning(f"trial {t['trial']} completed but did not succeed: {'; '.join(t['failed_criteria'])}")
    return 3 if missed else 0


def _run_lcm(args: argparse.Namespace, resolved, out: Path) -> int:
    """`run --robot lcm`: one trial over the LCM iiwa interface (drake_avic.hardware.run_lcm)."""
    from drake_avic.hardware import StartError, run_lcm

    if args.trials not in (None, 1) or args.resume is not None or args.meshcat or args.record_html:
        return _fail("--robot lcm runs one trial: not with --trials, --resume, --meshcat or --record-html")
    try:
        # Locked and marked as `run` in simulation is: --overwrite sets the run before aside until
        # this one's trial is written, and replaces only its marked files.
        with ownership.writing(out, ("summary.json", "trial_1/log.npz", "trial_1/overview.png"),
                               overwrite=args.overwrite, what=f"--out {out}"):
            summary = run_lcm(resolved, out, lcm_url=args.lcm_url, sim_robot=args.sim_robot, dry_run=args.dry_run)
    except StartError as exc:
        _logger.error(str(exc))
        return 1
    t = summary["trials"][0]
    status = "ok" if t["completed"] else f"STOPPED: {t.get('failure', '')}"
    _logger.info(f"lcm trial: {status}; tracking rms {1e3 * t['tracking_error_rms_m']:.2f} mm, "
              f"peak force {t['peak_force_N']:.1f} N, real-time factor {t['real_time_factor']:.2f}")
    _logger.info(f"results in {out}/ (summary.json, trial_1/log.npz, figures)")
    return _exit_code(summary["trials"])


def _workers_problem(args: argparse.Namespace) -> str | None:
    if args.workers is not None and args.workers < 1:
        return f"--workers: must be >= 1, got {args.workers}"
    if args.workers is not None and args.address is not None:
        return "--workers and --address: give one (the cluster at --address has its own CPUs)"
    if args.address is not None:
        from drake_avic.experiments.cluster import address_problem

        return address_problem(args.address)        # fails in seconds where Ray would wait minutes
    return None


def _reproduce(args: argparse.Namespace) -> int:
    import importlib

    if problem := _workers_problem(args):
        return _fail(problem)
    from drake_avic.experiments import cluster

    workers = args.workers or os.cpu_count() or 1
    with cluster.session(workers, args.address):        # one Ray session for every experiment's runs
        if args.experiment == "all":
            from drake_avic.experiments import report

            summary = report.run_all(args.out or Path("results"), quick=args.quick, workers=workers)
            return 1 if any(e["status"] != "ok" for e in summary["experiments"]) else 0
        experiment = importlib.import_module(f"drake_avic.experiments.{args.experiment}")
        out = args.out or Path("results") / args.experiment
        numbers = experiment.run(out, quick=args.quick, workers=workers)
    for name, ok, detail in experiment.targets(numbers):
        print(f"{'met ' if ok else 'MISS'} {name}: {detail}")
    print(f"report: {out / (args.experiment + '.md')}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    if problem := _workers_problem(args):
        return _fail(problem)
    if args.resume is not None:
        if args.scenario or args.out or args.grid or args.random or args.overrides or args.controller \
                or args.samples or args.seeds != 1 or args.trials is not None:
            return _fail(f"--resume {args.resume}: the sweep is the one planned in {args.resume}; "
                         "give no SCENARIO, --out or axes")
        out = args.resume
        if problem := _locked_problem(out, "--resume"):
            return _fail(problem)
    else:
        if args.scenario is None:
            return _fail("sweep: give a SCENARIO (or --resume DIR)")
        path = resolve_scenario_path(args.scenario)
        if not path.exists():
            return _fail(_unknown_scenario(args.scenario))
        out = args.out or Path("results") / "sweep"
        if problem := _out_problem(out):
            return _fail(problem)
    from drake_avic.experiments import sweep

    if args.resume is not None:
        spec = sweep.read_spec(out)
    else:
        kinds = [k.strip() for k in args.controller.split(",")] if args.controller else []
        spec = sweep.plan_sweep(path.read_text(encoding="utf-8"), str(path), args.grid, args.random, args.samples,
                                args.seeds, kinds, args.trials, args.overrides)
    rows = sweep.run_sweep(out, spec, args.workers, args.address, resume=args.resume is not None)
    counts = sweep.status_counts(rows)
    print(f"{len(spec.cells)} cells: {counts['ok']} ok, {counts['failed']} failed, {counts['error']} error; "
          f"table {out / sweep.TABLE}")
    if args.plot:
        print(f"figure {sweep.plot_sweep(out)}")
    return 0 if counts["ok"] == len(spec.cells) else 1


def _plot(args: argparse.Namespace) -> int:
    from drake_avic.experiments import sweep

    print(sweep.plot_sweep(args.sweep_dir))
    return 0


# The folder options, which an empty argument must not turn into the current folder.
_FOLDER_OPTIONS = {"out": "--out", "resume": "--resume", "run_dir": "RUN_DIR", "sweep_dir": "SWEEP_DIR"}
ERROR_LOG = "error.log"


def main(argv: Sequence[str] | None = None) -> int:
    """The command; never a traceback: bad input exits 2, Ctrl-C 130 and SIGTERM 143 (one line
    saying what was kept), any other error 1 (one line; the traceback in an error.log)."""
    args = _parser().parse_args(argv)
    configure_logging(args.verbosity)
    for name, option in _FOLDER_OPTIONS.items():
        if getattr(args, name, None) == "":
            return _fail(f"{option}: empty; give a folder")
    if args.command == "list":
        return _list()
    with _sigterm_interrupts() as stopped_by:
        try:
            return _command(args)
        except KeyboardInterrupt as exc:       # Ctrl-C, or SIGTERM (_sigterm_interrupts)
            _logger.error(str(exc) or f"{args.command}: interrupted; {_interrupted_kept(args)}")
            return 128 + stopped_by[0]
        except Exception as exc:
            # Imported only now (Drake with them): bad input is told in one line, exit 2.
            from drake_avic.runner import ResumeError
            from drake_avic.config import ScenarioError
            from drake_avic.experiments.cluster import ClusterError
            from drake_avic.experiments.sweep import SweepError

            if isinstance(exc, (ScenarioError, ResumeError, SweepError, ClusterError, ownership.FolderError)):
                return _fail(str(exc))
            return _unexpected(exc, _results_folder(args))


def _command(args: argparse.Namespace) -> int:
    if args.command == "export":
        return _export(args)
    if args.command == "reproduce":
        return _reproduce(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "plot":
        return _plot(args)
    return _run(args)


@contextmanager
def _sigterm_interrupts():
    """SIGTERM raises KeyboardInterrupt, as Ctrl-C does, so that a stop by `kill` keeps and says
    what Ctrl-C does; yields [the signal that stopped the command] (SIGINT until one does)."""
    stopped_by = [signal.SIGINT]
    if threading.current_thread() is not threading.main_thread():     # signals reach only that one
        yield stopped_by
        return

    def terminate(signum, frame):
        stopped_by[0] = signum
        raise KeyboardInterrupt
    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield stopped_by
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupted_kept(args: argparse.Namespace) -> str:
    """What an interruption outside the runner's and the sweep's trials leaves (they say it themselves)."""
    if args.command == "run":
        return f"{args.resume} unchanged" if args.resume else "no trial started, nothing written"
    if args.command == "reproduce":
        return "its results are incomplete; run it again"
    return "nothing kept"


def _results_folder(args: argparse.Namespace) -> Path | None:
    """The command's results folder, when it holds something: what the command wrote (an empty or
    a new --out is all `run` and `sweep` accept), or the folder it reads."""
    folder = {"run": lambda: args.resume or args.out or Path("results"),
              "sweep": lambda: args.resume or args.out or Path("results") / "sweep",
              "reproduce": lambda: args.out or Path("results", "" if args.experiment == "all" else args.experiment),
              "export": lambda: args.run_dir, "plot": lambda: args.sweep_dir}[args.command]()
    return folder if folder.is_dir() and any(folder.iterdir()) else None


def _unexpected(exc: Exception, folder: Path | None) -> int:
    """An error no check foresaw: one line naming it, the traceback appended to folder/error.log
    (a temporary file when there is no results folder, or it cannot be written); exit 1."""
    text = f"--- drake-avic {' '.join(sys.argv[1:])} ({time.strftime('%Y-%m-%d %H:%M:%S')})\n" + \
        "".join(traceback.format_exception(exc))
    log = None
    if folder is not None:
        try:
            with open(folder / ERROR_LOG, "a", encoding="utf-8") as f:
                f.write(text)
            log = folder / ERROR_LOG
            ownership.note_written(folder, [log])
        except OSError:
            pass
    if log is None:
        fd, name = tempfile.mkstemp(prefix="drake-avic-error-", suffix=".log", text=True)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        log = Path(name)
    lines = str(exc).strip().splitlines()
    notes = "; ".join(getattr(exc, "__notes__", ()))
    _logger.error(f"unexpected error: {type(exc).__name__}{': ' + lines[-1] if lines else ''}"
                  f"{f' ({notes})' if notes else ''}; traceback in {log}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
