"""Trials: build the station once, simulate each trial, log, summarise.

`run_trials` writes, into the output folder, `trial_K/log.npz` and
`trial_K/overview.png` per trial, `summary.json` (the results contract) and
`learned_state.json` after every trial, so a failing trial never loses the
ones before it. The controller's learned state carries over from trial to
trial and, through `learned_state.json`, to `--resume`.

After each trial `learned_state.json` is written first and `summary.json` last:
the summary is the commit point (Ctrl-C and SIGTERM wait for both writes). The
learned state before it stays in `learned_state.prev.json`: each records the
trials it has learned from (`trials_completed`), and `--resume` takes the one
that matches the summary's trial count (after a stop between the writes, the
previous one) and refuses a folder where neither does. Figures come after the
commit: one that fails is recorded in the trial's entry, the trial is kept.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_avic.io import metrics, ownership, plots, results
from drake_avic.io.ownership import FolderError, RunFolder
from drake_avic.io.progress import Progress
from drake_avic.io.replay import frame_task, make_meshcat
from drake_avic.config.scene_moves import scene_change_trials, scene_for_trial
from drake_avic.config import Scenario
from drake_avic import learned as learned_state
from drake_avic.closed_loop import ClosedLoop, build_closed_loop, judge
from drake_avic.learned import Learned
from drake_avic.resolved import MAX_RUN_STEPS, SETTLE_S, ResolvedScenario, resolve

CHECK_END_S = 0.5              # with contact handling, how often the re-timed end is looked at
_MISSING = object()
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_logger = logging.getLogger(__name__)


class ResumeError(ValueError):
    """`--resume DIR` names a folder that does not hold a resumable run of this scenario."""


@dataclass
class RunOptions:
    trials: int | None = None           # default: scenario.trials
    controller_kind: str | None = None  # default: scenario.controller.kind
    resume: bool = False                # continue the trials found in out_dir
    meshcat: Meshcat | None = None
    record_html: bool = False
    progress: bool = True               # a bar on a terminal, else periodic INFO lines; per trial and over trials
    learned_state: dict | None = None   # a learned_state.json's content to start from
    overwrite: bool = False             # out_dir holds a marked run: set it aside, deleted once trial 1 commits


def simulate_trial(loop: ClosedLoop, trial: int, learned: Learned = Learned(), label: str = "",
                   progress: bool = False) -> tuple[dict[str, np.ndarray], dict, Learned]:
    """One trial, begun from `learned`; returns (log, summary entry, what has been learned after
    it). A failure is recorded, not raised. `progress`: over simulated time, a bar on a terminal,
    else INFO lines (every 10 %, at most one a wall second)."""
    entry = results.empty_trial(trial)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.begin_trial(context, trial, learned)      # the arm, this trial's sensor noise, what was learned
    end_s = loop.plan_end_s(context) + SETTLE_S
    bar = Progress(end_s, label or f"trial {trial}", bar=sys.stderr.isatty(), logger=_logger, unit="s",
                   stats="{n:.2f}/{total:.2f} s [{elapsed}<{remaining}]", leave=False) if progress else None
    simulator.set_monitor(loop.monitor(bar.update_to if bar is not None else None))
    wall = time.perf_counter()
    failure = None
    stops: list[int] = []
    try:
        with _stops_noted(stops):
            simulator.Initialize()
            # A collision felt ends its slow window (the retimer's schedule shortens): the trial
            # ends SETTLE_S after the re-timed plan does, so advance in pieces and look again.
            while context.get_time() < end_s - 1e-9:
                simulator.AdvanceTo(min(end_s, context.get_time() + CHECK_END_S))
                end_s = min(end_s, loop.plan_end_s(context) + SETTLE_S)
                if bar is not None:
                    bar.set_total(end_s)
    except Exception as exc:           # the monitor's failure, a solver's, or any system's
        if stops:                      # a stop raised inside a callback, reported as another error
            raise KeyboardInterrupt from exc
        failure = _failure_message(exc, context.get_time())
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall
    log = loop.logs(context)
    sim_time = context.get_time()
    ended, learned = loop.end_trial(context)
    entry.update(metrics.trial_metrics(log, ended["duration_s"]))
    entry.update(ended)
    entry.update({"completed": failure is None,
                  "wall_time_s": wall, "real_time_factor": sim_time / wall if wall > 0 else 0.0})
    if failure is not None:
        entry["failure"] = failure
    return log, entry, learned


def _last_line(exc: Exception) -> str:
    """The last line of an exception's message (Drake's put the gist there), or ''."""
    lines = str(exc).strip().splitlines()
    return lines[-1] if lines else ""


def _failure_message(exc: Exception, t: float) -> str:
    """One line: a RuntimeError's last (Drake's and the monitor's say when); else type, message, t."""
    message = _last_line(exc)
    if isinstance(exc, RuntimeError) and message:
        return message
    return f"{type(exc).__name__}: {message} (at t = {t:.3f} s)"


@dataclass
class _Progress:
    """How far a run got: for the line an interruption prints, and what to clean up."""

    out_dir: Path
    created: Path | None        # the outermost folder this run made (None: out_dir was there)
    committed: int = 0          # trials in summary.json
    trial: int | None = None    # the trial under way (or just committed, while its figures are drawn)
    owned: RunFolder | None = None      # out_dir locked and claimed: its marker lists what this run wrote


def run_trials(scenario: Scenario | ResolvedScenario, out_dir: Path, options: RunOptions | None = None,
               source: str = "<scenario>") -> dict:
    """Simulate the scenario's trials into out_dir; returns the summary (also on disk). A plain
    Scenario is resolved first (`resolve`, with `options.controller_kind` and `source`).

    Ctrl-C or SIGTERM (KeyboardInterrupt) raises `results.Interrupted`, whose message says what
    was kept; any other exception gets that as a note. Either way the uncommitted trial's folder
    is removed, and out_dir too when this call made it and no trial was committed.

    out_dir is locked for the whole call (`ownership.RunFolder`: a second run into it raises
    FolderError naming this one's pid) and carries the marker listing every file this call
    writes; only those are ever removed. `options.overwrite`: the marked run in out_dir is set
    aside until trial 1 is committed, and put back if the call stops before that."""
    options = options or RunOptions()
    out_dir = Path(out_dir)
    resolved = scenario if isinstance(scenario, ResolvedScenario) else resolve(
        scenario, controller_kind=options.controller_kind, source=source)
    locked = None
    if options.resume and out_dir.is_dir():         # locked before it is read: no run writes it meanwhile
        locked = RunFolder(out_dir)
        locked.lock(f"--resume {out_dir}")
    try:
        # A bad --resume folder is told before the slow build, and nothing is created.
        resumed = _read_resume(out_dir, resolved) if options.resume else None
    except BaseException:
        locked.release() if locked else None
        raise
    progress = _Progress(out_dir, None if resumed else _first_missing(out_dir),
                         committed=len(resumed[0]) if resumed else 0)
    try:
        return _run(resolved, out_dir, options, resumed, progress, locked)
    except KeyboardInterrupt:
        raise results.Interrupted(f"interrupted {_stopped_at(progress)}; {_discard(progress)}") from None
    except Exception as exc:
        if not (isinstance(exc, FolderError) and progress.owned is None):   # else another run's folder:
            exc.add_note(f"{_stopped_at(progress)}; {_discard(progress)}")   # nothing of this run's there
        raise
    finally:
        for owned in {id(o): o for o in (locked, progress.owned) if o is not None}.values():
            owned.release()


def _claim(out_dir: Path, options: RunOptions, resumed, progress: _Progress, locked: RunFolder | None) -> RunFolder:
    """out_dir locked (if not yet) and claimed, its marker written first; `progress.owned` only once
    it is ours, so that a failure here discards nothing of another run's."""
    owned = locked or RunFolder(out_dir)
    what = f"--resume {out_dir}" if resumed is not None else f"--out {out_dir}"
    if locked is None:
        owned.lock(what)
    try:
        owned.claim(overwrite=options.overwrite, adopt=resumed is not None, what=what)
    except BaseException:
        owned.release()
        raise
    progress.owned = owned
    return owned


def _run(resolved: ResolvedScenario, out_dir: Path, options: RunOptions,
         resumed: tuple[list[dict], dict] | None, progress: _Progress, locked: RunFolder | None = None) -> dict:
    scenario, kind = resolved.scenario, resolved.kind
    summary = {"scenario": scenario.name, "controller": kind, **results.versions(),
               "nominal_duration_s": scenario.nominal_duration_s, "trials": []}
    if scenario.contact_handling.enabled:
        summary["desired_impact_force_N"] = scenario.desired_impact_force_N
    meshcat = options.meshcat
    if options.record_html and meshcat is None:
        meshcat = make_meshcat(quiet=True)       # only records the replay: no server message
        frame_task(meshcat, scenario.plan)
    built = time.perf_counter()
    first = (len(resumed[0]) if resumed is not None else 0) + 1
    loop = build_closed_loop(resolved.with_scene(scene_for_trial(scenario, first)), meshcat)
    _logger.debug(f"built the {kind} closed loop of {scenario.name} in {time.perf_counter() - built:.2f} s")
    out_dir.mkdir(parents=True, exist_ok=True)      # after the build: bad input leaves no folder
    owned = _claim(out_dir, options, resumed, progress, locked)
    learned = Learned()
    if options.learned_state is not None:         # checked as --resume checks its file
        if (problem := learned_state.problem(options.learned_state, resolved.law)) is not None:
            raise ResumeError(f"learned state to start from: {problem}")
        learned = loop.load_learned(options.learned_state)
    if resumed is not None:
        summary["trials"], state = resumed
        try:
            learned = loop.load_learned(state)
        except (AttributeError, KeyError, TypeError, ValueError, IndexError) as exc:
            raise ResumeError(f"--resume: {out_dir / results.LEARNED_STATE}: its learned state does not "
                              f"fit this controller ({type(exc).__name__}: {exc})") from None
    count = options.trials or scenario.trials
    last = first + count - 1
    committed_state = _learned_record(loop, learned, first - 1)
    # Nominal segment ends: the figure re-times them through the log's plan_time when it has one.
    segment_ends_s = np.cumsum([s.duration for s in scenario.plan.segments])
    trials_bar = Progress(count, scenario.name, bar=sys.stderr.isatty(), logger=_logger, unit="trial",
                          stats="{n_fmt}/{total_fmt} trials [{elapsed}<{remaining}, {rate_fmt}]",
                          min_s=0.0) if options.progress and count > 1 else None
    moves = scene_change_trials(scenario)
    for trial in range(first, last + 1):
        progress.trial = trial
        if trial > first and trial in moves:        # the world moved under what was learned
            loop = build_closed_loop(resolved.with_scene(scene_for_trial(scenario, trial)), meshcat)
            learned = loop.load_learned(committed_state)
        log, entry, learned = simulate_trial(loop, trial, learned, f"{scenario.name} trial {trial}/{last}",
                                             options.progress)
        if scenario.faults.scene_moves:
            entry["scene_moves"] = [asdict(m) for m in scenario.faults.scene_moves if m.trial <= trial]
        state = _learned_record(loop, learned, trial)
        if (problem := learned_state.problem(state, resolved.law)) is not None:
            # Never saved: every later trial would start from it and fail at once.
            entry["completed"] = False
            entry["failure"] = f"unusable learned state after the trial ({problem}); the one before it kept"
            state = {**committed_state, "trials_completed": trial}
        judge(entry, scenario, contacts_learned=scenario.contact_handling.enabled)
        _logger.info(trial_line(entry))
        trial_dir = out_dir / f"trial_{trial}"
        owned.add(trial_dir / "log.npz")
        results.write_log(trial_dir / "log.npz", log)
        _logger.debug(f"trial {trial}: {len(log['t'])} samples, {entry['wall_time_s']:.2f} s wall; "
                      f"wrote {trial_dir}")
        if options.record_html and meshcat is not None:
            html = meshcat.StaticHtml()
            owned.add(trial_dir / "replay.html")
            owned.add(out_dir / "replay.html")
            results.write_text(trial_dir / "replay.html", html)
            results.write_text(out_dir / "replay.html", html)   # the latest trial's
        summary["trials"].append(results.flag_non_finite(entry))
        with _signals_held():
            _commit(out_dir, summary, state, committed_state, owned)
            progress.committed, committed_state = trial, state
            owned.commit()                  # the old run set aside by --overwrite: gone now
        _draw_figures(scenario, log, summary, out_dir, f"{scenario.name}, {kind}, trial {trial}", segment_ends_s,
                      owned)
        if trials_bar is not None:
            trials_bar.update_to(trial - first + 1)
        if not summary["trials"][-1]["completed"]:
            break
    if trials_bar is not None:
        trials_bar.close()
    return summary


def _learned_record(loop: ClosedLoop, learned: Learned, trials_completed: int) -> dict:
    """learned_state.json's content after `trials_completed` trials."""
    scenario = loop.resolved.scenario
    return {"format": learned_state.FORMAT, "scenario": scenario.name, "controller": loop.resolved.kind,
            "trials_completed": trials_completed, "scenario_fields": _scenario_fields(scenario),
            **loop.dump_learned(learned)}


def _commit(out_dir: Path, summary: dict, state: dict, previous: dict, owned: RunFolder) -> None:
    """A trial's learned state, then summary.json, the commit point. The learned state before it
    is kept in learned_state.prev.json, so that a stop between the two writes resumes from it."""
    for name in (results.LEARNED_STATE_PREV, results.LEARNED_STATE, results.SUMMARY):
        owned.add(out_dir / name)
    if previous["trials_completed"] > 0:
        results.write_json(out_dir / results.LEARNED_STATE_PREV, previous)
    results.write_json(out_dir / results.LEARNED_STATE, state)
    results.write_json(out_dir / results.SUMMARY, summary)


def _draw_figures(scenario: Scenario, log: dict, summary: dict, out_dir: Path, title: str,
                  segment_ends_s: np.ndarray, owned: RunFolder) -> None:
    """The latest trial's figures, after its commit: one that fails is told, named in the trial's
    entry (`figure_error`, summary.json written again), and the trial stays."""
    entry = summary["trials"][-1]
    figures = [(out_dir / f"trial_{entry['trial']}" / "overview.png",
                lambda path: plots.plot_trial(log, path, title, segment_ends_s=segment_ends_s))]
    if scenario.contact_handling.enabled:
        figures.append((out_dir / "contact_learning.png",
                        lambda path: plots.plot_contact_learning(summary, path)))
    errors = []
    for path, draw in figures:
        try:
            owned.add(path)
            draw(path)
        except Exception as exc:        # matplotlib's own, or a value it cannot draw
            errors.append(f"{path.name}: {type(exc).__name__}: {_last_line(exc)}")
    if errors:
        entry["figure_error"] = "; ".join(errors)
        _logger.warning(f"trial {entry['trial']}: figure not drawn ({entry['figure_error']}); the trial is kept")
        with _signals_held():
            results.write_json(out_dir / results.SUMMARY, summary)


@contextmanager
def _on_stop(handle):
    """In the block Ctrl-C and SIGTERM call `handle(signum, frame, the handler before)`; after it
    the handlers before are back. Outside the main thread (no signal handlers there): nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
    for s in _STOP_SIGNALS:
        signal.signal(s, lambda signum, frame: handle(signum, frame, previous[signum]))
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def _stops_noted(stops: list[int]):
    """Ctrl-C and SIGTERM act as before, and are noted in `stops`: the KeyboardInterrupt one of them
    raises inside a Drake callback can reach the simulator's caller as another exception (pybind11
    turns an error while converting a callback's arguments into a TypeError), and is still a stop."""
    def note(signum, frame, previous):
        stops.append(signum)
        if callable(previous):
            previous(signum, frame)
        else:                          # the default action (SIGTERM's: end the process)
            signal.signal(signum, previous)
            signal.raise_signal(signum)
    with _on_stop(note):
        yield


@contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM wait until the block has run (a commit's writes are not split by them),
    then take effect as usual."""
    caught: list[int] = []
    try:
        with _on_stop(lambda signum, frame, previous: caught.append(signum)):
            yield
    finally:
        if caught:
            signal.raise_signal(caught[0])


def _first_missing(folder: Path) -> Path | None:
    """The outermost of `folder` and its parents that does not exist (None: `folder` exists)."""
    missing = None
    for path in (folder, *folder.parents):
        if path.exists():
            break
        missing = path
    return missing


def _stopped_at(progress: _Progress) -> str:
    if progress.trial is None:
        return f"before trial {progress.committed + 1}"
    return f"after trial {progress.trial}" if progress.trial <= progress.committed else f"in trial {progress.trial}"


def _discard(progress: _Progress) -> str:
    """Remove what was not committed, and only files this run wrote (its marker's list): the trial
    under way's; with no trial committed every one, the old run set aside by --overwrite put back,
    and out_dir (and the empty parents made with it) when this run made it and it is empty again.
    Says what was kept."""
    out_dir, owned = progress.out_dir, progress.owned
    if owned is None:                       # never claimed: nothing of this run's is there
        return "nothing kept"
    if progress.trial is not None and progress.trial > progress.committed:
        owned.discard(under=f"trial_{progress.trial}")
    if progress.committed == 0:
        owned.discard()
        if owned.previous is not None:
            owned.restore()
            return f"nothing kept; the run before in {out_dir} is back"
        if progress.created is None:
            return "nothing kept"
        owned.release()
        (out_dir / ownership.LOCK).unlink(missing_ok=True)
        for folder in (out_dir, *out_dir.parents):     # only those this run made, and only if empty
            if folder == progress.created.parent:
                break
            try:
                folder.rmdir()
            except OSError:
                return f"nothing kept (what this run wrote in {out_dir} removed)"
        return f"nothing kept ({out_dir} removed)"
    kept = "trial 1" if progress.committed == 1 else f"trials 1-{progress.committed}"
    return f"{kept} kept; continue with `--resume {out_dir}`"


def trial_line(entry: dict) -> str:
    """A finished trial in one line (two with contacts): status and the criteria it failed,
    tracking, forces, speed; the impacts and the contacts missed."""
    if not entry["completed"]:
        status = f"FAILED: {entry.get('failure', '')}"
    else:
        status = "ok" if entry["succeeded"] else f"completed, NOT SUCCEEDED: {'; '.join(entry['failed_criteria'])}"
    force = "" if entry["force_error_rms_N"] is None else f", force error rms {entry['force_error_rms_N']:.2f} N"
    line = (f"trial {entry['trial']}: {status}; tracking rms {1e3 * entry['tracking_error_rms_m']:.2f} mm{force}, "
            f"peak force {entry['peak_force_N']:.1f} N, real-time factor {entry['real_time_factor']:.2f}")
    impacts = [f"{c['name']} {c['impact_force_N']:.1f} N" for c in entry["contacts"]
               if c["kind"] == "collision" and c["detected"] and not c["recontact"]]
    missed = [c["name"] for c in entry["contacts"] if not c["detected"]]
    if impacts or missed:
        line += (f"\n  task {entry['duration_s']:.2f} s ({entry['time_in_transition_s']:.2f} s in transition); "
                 f"impacts: {', '.join(impacts) or 'none'}" + (f"; not felt: {', '.join(missed)}" if missed else ""))
    return line


def _read_resume(out_dir: Path, resolved: ResolvedScenario) -> tuple[list[dict], dict]:
    """(earlier trials, learned state) from out_dir, checked whole; ResumeError names what is wrong."""
    scenario, kind = resolved.scenario, resolved.kind
    summary_path, state_path = out_dir / results.SUMMARY, out_dir / results.LEARNED_STATE
    if not out_dir.is_dir():
        raise ResumeError(f"--resume {out_dir}: no such folder")
    if not summary_path.exists() or not state_path.exists():
        raise ResumeError(f"--resume {out_dir}: no {results.SUMMARY} and {results.LEARNED_STATE} there")
    if (problem := _unwritable(out_dir)) is not None:
        raise ResumeError(f"--resume {out_dir}: cannot write in it ({problem})")
    previous = _read_object(summary_path)
    trials = previous.get("trials")
    if not isinstance(trials, list):
        raise ResumeError(f"--resume: {summary_path}: 'trials' is not a list of trials")
    if problems := results.contract_problems(previous):
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ResumeError(f"--resume: {summary_path}: {problems[0]}{more}")
    if (numbers := [t["trial"] for t in trials]) != list(range(1, len(trials) + 1)):
        raise ResumeError(f"--resume: {summary_path}: the trials are numbered {numbers}, not from 1 on")
    state_path, state = _committed_state(out_dir, len(trials))
    if state.get("format") not in learned_state.READABLE_FORMATS:
        raise ResumeError(f"--resume: {state_path}: format {state.get('format')!r} is not one this version "
                          f"reads ({', '.join(map(str, learned_state.READABLE_FORMATS))})")
    optional = (dict, type(None))
    for key, kinds in (("controller_state", dict), ("mode_library", optional), ("contact_handling", optional)):
        if not isinstance(state.get(key, {}), kinds):
            raise ResumeError(f"--resume: {state_path}: {key!r} is a JSON {type(state[key]).__name__}, "
                              "not an object")
    for path, record in ((summary_path, previous), (state_path, state)):
        for key, expected in (("scenario", scenario.name), ("controller", kind)):
            if record.get(key) != expected:
                raise ResumeError(f"--resume {out_dir}: {path.name} holds {key} {record.get(key)!r}, "
                                  f"not {expected!r}")
    if state.get("trials_completed") != len(trials):
        raise ResumeError(f"--resume: {state_path}: trials_completed is {state.get('trials_completed')!r} "
                          f"but {summary_path} holds {len(trials)} trials (the run stopped between the two)")
    if (problem := _state_problem(state, resolved)) is not None:
        raise ResumeError(f"--resume: {state_path}: {problem}")
    if "scenario_fields" in state:
        changed = _changed_fields(state["scenario_fields"], _scenario_fields(scenario))
        if changed:
            _logger.warning(f"--resume {out_dir}: the scenario differs from the resumed run's "
                            f"in {', '.join(changed)}")
    return list(trials), state


def _unwritable(folder: Path) -> str | None:
    """Why no file can be made in `folder` (tried: permissions, a read-only disk), or None."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-test")
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    os.close(fd)
    os.unlink(probe)
    return None


def _committed_state(out_dir: Path, trials: int) -> tuple[Path, dict]:
    """The learned state that goes with summary.json's `trials`: learned_state.json, or after a
    stop between a trial's two writes (it holds one trial more) learned_state.prev.json."""
    path, prev_path = out_dir / results.LEARNED_STATE, out_dir / results.LEARNED_STATE_PREV
    state = _read_object(path)
    if state.get("trials_completed") == trials + 1 and prev_path.exists():
        prev = _read_object(prev_path)
        if prev.get("trials_completed") == trials:
            _logger.warning(f"--resume {out_dir}: trial {trials + 1} was not committed (the run stopped "
                            f"before writing it to {results.SUMMARY}); it runs again, from {prev_path.name}")
            return prev_path, prev
    return path, state


def _state_problem(state: dict, resolved: ResolvedScenario) -> str | None:
    """Whether the learned state is usable (`learned.problem`, with the resolved law) and made
    for the scenario's expected contacts."""
    scenario = resolved.scenario
    law = resolved.law if state.get("controller_state") else None
    if (problem := learned_state.problem(state, law)) is not None:
        return problem
    handling = state.get("contact_handling") or {}
    names, expected = handling.get("expected_names"), [c.name for c in scenario.expected_contacts]
    if scenario.contact_handling.enabled and names is not None and list(names) != expected:
        return f"its expected contacts {names} are not the scenario's {expected}"
    return None


def _read_object(path: Path) -> dict:
    """A JSON object from path; ResumeError if it is not readable or not an object."""
    try:
        data = results.read_json(path)
    except (OSError, ValueError) as exc:      # ValueError: JSONDecodeError, UnicodeDecodeError
        raise ResumeError(f"--resume: {path}: not readable JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ResumeError(f"--resume: {path}: a JSON {type(data).__name__}, not an object")
    return data


def _scenario_fields(scenario: Scenario) -> dict:
    """The scenario as JSON would give it back (tuples as lists)."""
    return json.loads(json.dumps(asdict(scenario)))


def _flatten(value, path: str = "") -> dict:
    """{'surfaces[0].friction': 0.3, ...}; lists of numbers stay one value."""
    if isinstance(value, dict):
        items = [(f"{path}.{k}" if path else str(k), v) for k, v in value.items()]
    elif isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        items = [(f"{path}[{i}]", v) for i, v in enumerate(value)]
    else:
        return {path: value}
    return {k: v for key, item in items for k, v in _flatten(item, key).items()}


def _changed_fields(old: dict, new: dict) -> list[str]:
    """Fields that differ between two `_scenario_fields` (the trial count may change)."""
    a, b = _flatten(old), _flatten(new)
    return sorted(k for k in a.keys() | b.keys() if k != "trials" and a.get(k, _MISSING) != b.get(k, _MISSING))
