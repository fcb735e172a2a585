"""The results contract on disk: summary.json, trial_K/log.npz, learned_state.json.

Every file is written atomically (a temporary file in the same folder, then
`os.replace`), so a crash never leaves a half-written result behind.
"""
from __future__ import annotations

import json
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import drake_avic

SUMMARY = "summary.json"
LEARNED_STATE = "learned_state.json"


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)       # mkstemp makes 0600; results are for sharing
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text(path: Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_bytes(path: Path, data: bytes) -> Path:
    return _atomic(path, lambda f: f.write(data))


def write_json(path: Path, data: Any) -> Path:
    return write_text(path, json.dumps(data, indent=2) + "\n")


def read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def write_log(path: Path, log: Mapping[str, np.ndarray]) -> Path:
    """One trial's signals as a compressed .npz (`t` and one array per signal)."""
    return _atomic(path, lambda f: np.savez_compressed(f, **log))


def read_log(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def versions() -> dict[str, str]:
    try:
        drake_version = metadata.version("drake")
    except metadata.PackageNotFoundError:
        drake_version = "unknown"
    return {"package_version": drake_avic.__version__, "drake_version": drake_version}


def empty_trial(trial: int) -> dict[str, Any]:
    """A trial entry with every contract field, before anything is measured."""
    return {
        "trial": trial, "completed": False, "succeeded": False, "failed_criteria": [], "duration_s": 0.0,
        "tracking_error_rms_m": 0.0, "tracking_error_max_m": 0.0, "force_error_rms_N": None,
        "force_error_max_N": None, "stiffness_mean_N_m": 0.0,
        "peak_force_N": 0.0, "peak_acceleration_m_s2": 0.0, "peak_jerk_m_s3": 0.0,
        "time_in_transition_s": 0.0, "mode_count": 0, "modes": [], "contacts": [],
        "wall_time_s": 0.0, "real_time_factor": 0.0,
    }
