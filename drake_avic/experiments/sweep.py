"""Sweeps and Monte-Carlo studies on Ray: a grid (and random samples) of scenario fields, controllers
and seeds; each cell a `runner.run_trials` into ``DIR/cells/<id>/`` inside a Ray task.

Drake diagrams cannot be pickled: a task ships the scenario's YAML text, its ``--set`` overrides and
its seed, and the worker (a Ray worker process, never a fork of this one) builds its own diagram.
The sweep is planned once into ``DIR/sweep.json`` (the scenario text and every cell), so
``--resume DIR`` runs exactly the cells that are not complete. After each finished cell its record
is written to ``cells/<id>/cell.json`` and the whole table ``sweep.csv`` is rewritten atomically:
Ctrl-C keeps every finished cell and a valid table.

A cell's status: ``ok`` (every trial completed), ``failed`` (a trial failed: diverged, a joint
limit; the runner's failure message), ``error`` (an exception, or its worker died twice: Ray
retries a task whose worker dies once, ``max_retries=1``). ``--resume`` reruns only ``error``
and missing cells: a failed trial is a result, an error is not.
"""
from __future__ import annotations

import csv
import io
import itertools
import logging
import os
import re
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from drake_avic.experiments import cluster
from drake_avic.io import ownership, results
from drake_avic.io.progress import Progress

_logger = logging.getLogger(__name__)

SWEEP = "sweep.json"
TABLE = "sweep.csv"
CELL = "cell.json"
ATTEMPTS = "attempts.txt"        # one line per start of the cell: the worker's host, pid and Ray node
FORMAT = 1
DONE = ("ok", "failed")          # statuses --resume keeps
CELLS = "cells"
CELL_ID = re.compile(r"[0-9A-Za-z][0-9A-Za-z_-]{0,63}")     # we write 0000, 0001, ...
# The summary.json trial entry's scalar fields (docs/formats.md, "Results"), one column each.
METRICS = tuple(k for k, v in results.empty_trial(0).items() if not isinstance(v, list) and k != "trial") + (
    "failure",)


class SweepError(ValueError):
    """A sweep's arguments or its --resume folder are not usable (told in one line, exit 2)."""


@dataclass
class Axis:
    """One swept field: its ``--set`` path and the values, as ``--set`` text."""

    field: str
    values: list[str]
    random: bool = False


@dataclass
class SweepSpec:
    """Everything a sweep runs: planned once, stored in DIR/sweep.json."""

    scenario_text: str
    source: str
    axes: list[Axis]
    cells: list[dict]               # {"id", "values": {field: text}, "controller", "seed", "overrides"}
    trials: int | None = None       # per cell; default: the scenario's
    overrides: list[str] = field(default_factory=list)     # --set, every cell


def split_values(text: str) -> list[str]:
    """``0.2,0.4`` -> ['0.2', '0.4']; commas inside brackets stay (``[0,1],[1,0]``)."""
    out, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"[": 1, "{": 1, "]": -1, "}": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    out.append(text[start:].strip())
    return out


def _assignment(text: str, option: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise SweepError(f"{option} {text}: expected FIELD=VALUE")
    return name.strip(), value.strip()


def parse_grid(text: str) -> Axis:
    """``--grid FIELD=V1,V2,...``."""
    name, values = _assignment(text, "--grid")
    items = split_values(values)
    if any(not v for v in items):
        raise SweepError(f"--grid {text}: an empty value")
    return Axis(name, items)


def parse_random(text: str, samples: int, rng: np.random.Generator) -> Axis:
    """``--random FIELD=LOW:HIGH``: `samples` values drawn uniformly (6 significant digits, so the
    table shows exactly the value simulated)."""
    name, bounds = _assignment(text, "--random")
    try:
        low, high = (float(b) for b in bounds.split(":"))
    except ValueError:
        raise SweepError(f"--random {text}: expected FIELD=LOW:HIGH with two numbers") from None
    if not low < high:
        raise SweepError(f"--random {text}: LOW must be below HIGH")
    return Axis(name, [f"{v:.6g}" for v in rng.uniform(low, high, samples)], random=True)


def plan_sweep(scenario_text: str, source: str, grid: Sequence[str] = (), random: Sequence[str] = (),
               samples: int = 0, seeds: int = 1, controllers: Sequence[str] = (), trials: int | None = None,
               overrides: Sequence[str] = (), sample_seed: int = 0) -> SweepSpec:
    """The cells: the grid's product x the random samples (drawn jointly) x controllers x seeds.
    Every cell's scenario is parsed here, so a bad field path or value is told before anything runs
    (`ScenarioError`). Seed i of a cell is the scenario's seed + i."""
    from drake_avic.config import parse_scenario
    from drake_avic.core.laws.registry import law_kinds

    if random and samples < 1:
        raise SweepError("--random needs --samples N (N >= 1)")
    if seeds < 1:
        raise SweepError(f"--seeds: must be >= 1, got {seeds}")
    if trials is not None and trials < 1:
        raise SweepError(f"--trials: must be >= 1, got {trials}")
    for kind in controllers:
        if kind not in law_kinds():
            raise SweepError(f"--controller {kind}: unknown; kinds: {', '.join(law_kinds())}")
    rng = np.random.default_rng(sample_seed)
    axes = [parse_grid(g) for g in grid] + [parse_random(r, samples, rng) for r in random]
    names = [a.field for a in axes]
    if len(set(names)) != len(names):
        raise SweepError(f"a field swept twice: {', '.join(names)}")
    base = parse_scenario(scenario_text, source, overrides)
    grid_points = itertools.product(*(a.values for a in axes if not a.random))
    random_axes = [a for a in axes if a.random]
    random_points = list(zip(*(a.values for a in random_axes))) if random_axes else [()]
    grid_names = [a.field for a in axes if not a.random]
    cells = []
    for g, r in itertools.product(list(grid_points), random_points):
        values = dict(zip(grid_names + [a.field for a in random_axes], g + r))
        for kind in controllers or (base.controller.kind,):
            for i in range(seeds):
                cell_overrides = [*overrides, *(f"{k}={v}" for k, v in values.items()), f"seed={base.seed + i}"]
                parse_scenario(scenario_text, source, cell_overrides)
                cells.append({"id": f"{len(cells):04d}", "values": values, "controller": kind,
                              "seed": base.seed + i, "overrides": cell_overrides})
    return SweepSpec(scenario_text, source, axes, cells, trials, list(overrides))


def write_spec(out_dir: Path, spec: SweepSpec) -> None:
    results.write_json(out_dir / SWEEP, {
        "format": FORMAT, "source": spec.source, "scenario_text": spec.scenario_text,
        "axes": [vars(a) for a in spec.axes], "trials": spec.trials, "overrides": spec.overrides,
        "cells": spec.cells})


def read_spec(out_dir: Path) -> SweepSpec:
    """The sweep planned in out_dir (for --resume and plot); SweepError if there is none."""
    path = Path(out_dir) / SWEEP
    try:
        data = results.read_json(path)
    except (OSError, ValueError) as exc:
        raise SweepError(f"{out_dir}: no readable {SWEEP} ({exc})") from None
    if not isinstance(data, dict) or type(data.get("format")) is not int or data["format"] != FORMAT:
        raise SweepError(f"{path}: not a sweep of format {FORMAT}")
    try:
        spec = SweepSpec(data["scenario_text"], data["source"], [Axis(**a) for a in data["axes"]],
                         data["cells"], data["trials"], data["overrides"])
    except (KeyError, TypeError) as exc:
        raise SweepError(f"{path}: not a sweep of format {FORMAT} ({type(exc).__name__}: {exc})") from None
    if (problem := _cells_problem(Path(out_dir), spec.cells)) is not None:
        raise SweepError(f"{path}: {problem}")
    return spec


def _cells_problem(out_dir: Path, cells: object) -> str | None:
    """Why a sweep.json's cells are not ones we wrote, or None: each an object whose id is a plain
    name (no `..`, no separator, not absolute) naming a folder inside DIR/cells/, ids unique."""
    if not isinstance(cells, list):
        return "'cells' is not a list"
    seen = set()
    for i, cell in enumerate(cells):
        if not isinstance(cell, dict):
            return f"cells[{i}] is not an object"
        cid = cell.get("id")
        if not isinstance(cid, str) or not CELL_ID.fullmatch(cid):
            return f"cells[{i}].id {cid!r} is not a cell id (letters, digits, _ and -)"
        if (problem := ownership.path_problem(out_dir, f"{CELLS}/{cid}/{CELL}")) is not None:
            return f"cells[{i}].id: {problem}"
        if cid in seen:
            return f"cells[{i}].id {cid!r} twice"
        seen.add(cid)
        if not isinstance(cell.get("overrides"), list) or not all(isinstance(o, str) for o in cell["overrides"]) \
                or not isinstance(cell.get("values"), dict) or not isinstance(cell.get("controller"), str):
            return f"cells[{i}]: its overrides, values or controller are not as a sweep writes them"
    return None


# --------------------------------------------------------------------------
# One cell, in a Ray worker
# --------------------------------------------------------------------------

def run_cell(task: dict) -> dict:
    """Simulate one cell's trials into ``task["cell_dir"]``; its record (status, error, the trials'
    metrics). `task`: the scenario's "text" and "source", the "cell", "trials" (None: the scenario's).
    Any exception is recorded, not raised: only a dead worker makes Ray retry the task."""
    import ray

    from drake_avic.config import check_plan_reachable, parse_scenario
    from drake_avic.runner import RunOptions, run_trials

    cell, cell_dir, source = task["cell"], Path(task["cell_dir"]), task["source"]
    cell_dir.mkdir(parents=True, exist_ok=True)
    worker = f"{socket.gethostname()}:{os.getpid()}:{ray.get_runtime_context().get_node_id()[:8]}"
    with open(cell_dir / ATTEMPTS, "a") as f:       # a retried cell shows two lines
        f.write(worker + "\n")
    wall = time.perf_counter()
    record = {"id": cell["id"], "worker": worker, "trials": []}
    try:
        scenario = parse_scenario(task["text"], source, cell["overrides"])
        check_plan_reachable(scenario, source)
        # A killed attempt's results (its marker's files, nothing else) are replaced by this one's.
        summary = run_trials(scenario, cell_dir, RunOptions(trials=task["trials"], controller_kind=cell["controller"],
                                                            progress=False, overwrite=True), source=source)
        record["trials"] = [{k: t.get(k) for k in ("trial",) + METRICS} for t in summary["trials"]]
        failed = [t for t in summary["trials"] if not t["completed"]]
        record["status"] = "failed" if failed else "ok"
        record["error"] = failed[0].get("failure", "") if failed else ""
    except Exception as exc:
        record["status"] = "error"
        record["error"] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}"
        record["traceback"] = traceback.format_exc()
    record["wall_time_s"] = time.perf_counter() - wall
    record["attempts"] = len((cell_dir / ATTEMPTS).read_text().splitlines())
    return record


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------

def table_rows(spec: SweepSpec, records: dict[str, dict]) -> list[dict]:
    """One row per finished cell and trial (one row for a cell with no trial), in cell order."""
    rows = []
    for cell in spec.cells:
        record = records.get(cell["id"])
        if record is None:
            continue
        head = {"cell": cell["id"], "controller": cell["controller"], "seed": cell["seed"], **cell["values"],
                "status": record["status"], "error": record.get("error", ""), "attempts": record.get("attempts", 0),
                "worker": record.get("worker", ""), "cell_wall_time_s": record.get("wall_time_s", 0.0)}
        for trial in record["trials"] or [{}]:
            rows.append({**head, "trial": trial.get("trial", ""), **{k: trial.get(k, "") for k in METRICS}})
    return rows


def columns(spec: SweepSpec) -> list[str]:
    return (["cell", "controller", "seed", *(a.field for a in spec.axes), "trial", "status", "error", "attempts",
             "worker", "cell_wall_time_s", *METRICS])


def write_table(out_dir: Path, spec: SweepSpec, records: dict[str, dict]) -> list[dict]:
    """sweep.csv (and sweep.parquet when pyarrow is importable), each written atomically."""
    rows = table_rows(spec, records)
    text = io.StringIO()
    writer = csv.DictWriter(text, columns(spec), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    results.write_text(out_dir / TABLE, text.getvalue())
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return rows
    table = pa.Table.from_pylist([{k: ("" if r.get(k) is None else str(r.get(k))) for k in columns(spec)}
                                  for r in rows])
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    results.write_bytes(out_dir / "sweep.parquet", sink.getvalue().to_pybytes())
    return rows


def read_table(out_dir: Path) -> list[dict]:
    with open(Path(out_dir) / TABLE, newline="") as f:
        return list(csv.DictReader(f))


def finished_records(out_dir: Path, spec: SweepSpec) -> dict[str, dict]:
    """The records of the cells already complete in out_dir (status ok or failed)."""
    out = {}
    for cell in spec.cells:
        path = Path(out_dir) / CELLS / cell["id"] / CELL
        if path.is_file() and not path.is_symlink():
            try:
                record = results.read_json(path)
            except (OSError, ValueError, RecursionError):
                continue                # unreadable: the cell runs again
            if isinstance(record, dict) and record.get("status") in DONE and isinstance(record.get("trials"), list):
                out[cell["id"]] = record
    return out


# --------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------

def run_sweep(out_dir: Path, spec: SweepSpec, workers: int | None = None, address: str | None = None,
              resume: bool = False) -> list[dict]:
    """Run the cells of `spec` not yet complete in out_dir on Ray (a local cluster of `workers` CPUs,
    or the cluster at `address`); returns the table's rows. Progress over cells with an ETA (a bar
    on a terminal, else lines) and a line per finished cell on the package's logger."""
    out_dir = Path(out_dir).absolute()
    if (problem := _cells_problem(out_dir, spec.cells)) is not None:
        raise SweepError(f"{out_dir}: {problem}")
    out_dir.mkdir(parents=True, exist_ok=True)
    owned = ownership.RunFolder(out_dir)         # the driver holds the sweep's folder; each cell its own
    try:
        owned.lock(f"sweep {out_dir}")
    except ownership.FolderError as exc:
        raise SweepError(str(exc)) from None
    try:
        return _run_sweep(out_dir, spec, workers, address, resume)
    finally:
        owned.release()


def _run_sweep(out_dir: Path, spec: SweepSpec, workers: int | None, address: str | None, resume: bool) -> list[dict]:
    records = finished_records(out_dir, spec) if resume else {}
    if not resume:
        write_spec(out_dir, spec)
    todo = [c for c in spec.cells if c["id"] not in records]
    write_table(out_dir, spec, records)
    if not todo:
        _logger.info("sweep: all %d cells complete in %s", len(spec.cells), out_dir)
        return table_rows(spec, records)
    tasks = [{"text": spec.scenario_text, "source": spec.source, "trials": spec.trials, "cell": c,
              "cell_dir": str(out_dir / "cells" / c["id"])} for c in todo]
    start = time.perf_counter()
    with cluster.session(workers, address):
        _logger.info("sweep: %d of %d cells to run on %d CPUs (Ray up in %.1f s)",
                     len(todo), len(spec.cells), cluster.cpus(), time.perf_counter() - start)
        progress = Progress(len(todo), "sweep", bar=sys.stderr.isatty(), logger=_logger, unit="cell")
        try:
            for i, record in cluster.imap_unordered(run_cell, tasks, return_exceptions=True):
                cell = todo[i]
                if isinstance(record, Exception):       # its worker died twice, or its node
                    attempts = out_dir / "cells" / cell["id"] / ATTEMPTS
                    record = {"id": cell["id"], "status": "error", "trials": [], "worker": "", "wall_time_s": 0.0,
                              "error": f"{type(record).__name__}: {str(record).strip().splitlines()[0]}",
                              "attempts": len(attempts.read_text().splitlines()) if attempts.exists() else 0}
                results.write_json(out_dir / "cells" / cell["id"] / CELL, record)
                records[cell["id"]] = record
                write_table(out_dir, spec, records)
                note = "" if record["status"] == "ok" else f": {record['error']}"
                _logger.info("sweep: cell %s %s%s (%.1f s)", cell["id"], record["status"], note,
                             record["wall_time_s"])
                progress.update_to(progress.n + 1)
        except KeyboardInterrupt:       # Ctrl-C or SIGTERM: `drake-avic` prints this one line
            raise results.Interrupted(f"sweep: interrupted; {len(records)} of {len(spec.cells)} cells in "
                                      f"{out_dir / TABLE} (--resume {out_dir} runs the rest)") from None
        finally:
            progress.close()
    return table_rows(spec, records)


def status_counts(rows: Iterable[dict]) -> dict[str, int]:
    cells = {r["cell"]: r["status"] for r in rows}
    return {s: sum(1 for v in cells.values() if v == s) for s in ("ok", "failed", "error")}


def plot_sweep(out_dir: Path) -> Path:
    """DIR/sweep.png: each metric against each swept axis (`plots.sweep_figure`)."""
    from drake_avic.io import plots

    spec = read_spec(out_dir)
    if not spec.axes:
        raise SweepError(f"plot {out_dir}: the sweep has no axis to draw against (give --grid or --random)")
    rows = read_table(out_dir)
    fig = plots.sweep_figure(rows, [(a.field, a.random) for a in spec.axes], METRICS,
                             f"sweep of {Path(spec.source).name}: {len({r['cell'] for r in rows})} cells")
    return plots.save_figure(fig, Path(out_dir) / "sweep.png")
