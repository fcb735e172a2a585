"""Shared by the experiments: runs as Ray tasks, table formatting, lag."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_avic.experiments import cluster
from drake_avic.io.resources import builtin_diagrams

_logger = logging.getLogger(__name__)


@dataclass
class Job:
    """One `run_trials` of a built-in diagram, run as a Ray task."""

    label: str
    diagram: str
    out_dir: Path
    overrides: list[str] = field(default_factory=list)
    trials: int = 1
    learned_state_from: Path | None = None    # a learned_state.json to start from


def run_job(job: Job) -> dict:
    # Imported in the worker: the driver needs no Drake, and each run builds its own diagrams.
    from drake_avic.io.results import read_json
    from drake_avic.runner import RunOptions, run_trials
    from drake_avic.config import load_scenario

    scenario = load_scenario(builtin_diagrams()[job.diagram], job.overrides)
    state = None
    if job.learned_state_from is not None:
        state = read_json(job.learned_state_from)
    # overwrite: an earlier reproduction's run there (its marked files only) is replaced.
    return run_trials(scenario, job.out_dir, RunOptions(trials=job.trials, learned_state=state,
                                                        progress=False, overwrite=True))


def run_jobs(jobs: list[Job], workers: int = 2) -> list[dict]:
    """Run jobs as Ray tasks (`cluster.imap_unordered`: in `reproduce`'s session, else a local cluster
    of `workers` CPUs), logging progress; the summaries in the jobs' order."""
    summaries: list[dict | None] = [None] * len(jobs)
    for done, (i, summary) in enumerate(cluster.imap_unordered(run_job, jobs, workers), 1):
        summaries[i] = summary
        _logger.info(f"  [{done}/{len(jobs)}] {jobs[i].label}")
    return summaries  # type: ignore[return-value]


def lag_s(log: dict, min_speed: float = 0.02) -> float:
    """Mean time the tool trails the target: along-track error over planned speed."""
    v = log["desired_velocity"][:, :3]
    speed = np.linalg.norm(v, axis=1)
    moving = speed > min_speed
    if not moving.any():
        return 0.0
    along = np.einsum("ij,ij->i", log["desired_pose"][moving, :3] - log["tool_pose"][moving, :3],
                      v[moving] / speed[moving, None])
    return float(np.mean(along / speed[moving]))


def markdown_table(header: list[str], rows: list[list]) -> str:
    def fmt(x):
        return f"{x:.4g}" if isinstance(x, float) else str(x)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)
