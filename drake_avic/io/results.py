"""The results contract on disk: summary.json, trial_K/log.npz, learned_state.json.

Every file is written atomically (a temporary file in the same folder, then
`os.replace`), so a crash never leaves a half-written result behind. JSON is strict (no NaN
or Infinity): a non-finite number is written as null and its path listed in "non_finite".
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

import drake_avic
from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS

SUMMARY = "summary.json"
LEARNED_STATE = "learned_state.json"
LEARNED_STATE_PREV = "learned_state.prev.json"   # the one before, until the next summary.json is written
NON_FINITE = "non_finite"


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a run; the message says what was kept and how to continue."""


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


def finite(value: Any, path: str = "") -> tuple[Any, list[str]]:
    """(`value` with every non-finite float replaced by None, the paths of those, as in
    'trials[1].peak_force_N')."""
    if isinstance(value, float):
        return (value, []) if math.isfinite(value) else (None, [path])
    if isinstance(value, dict):
        items = [(k, finite(v, f"{path}.{k}" if path else str(k))) for k, v in value.items()]
        return {k: v for k, (v, _) in items}, [p for _, (_, paths) in items for p in paths]
    if isinstance(value, (list, tuple)):
        items = [finite(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return [v for v, _ in items], [p for _, paths in items for p in paths]
    return value, []


def flag_non_finite(data: dict) -> dict:
    """`data` with its non-finite numbers as None, their paths added to its "non_finite" list."""
    clean, paths = finite(data)
    if paths:
        clean[NON_FINITE] = list(clean.get(NON_FINITE) or []) + paths
    return clean


def write_json(path: Path, data: Any) -> Path:
    """Strict JSON: a non-finite number is written as null (`flag_non_finite` for an object)."""
    data = flag_non_finite(data) if isinstance(data, dict) else finite(data)[0]
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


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


# The summary.json contract (docs/formats.md, "Results"): each field and the JSON types it may
# take (None: null). Every field is present in every entry; more fields may be added.
NUMBER, VECTOR = (int, float), "vector"          # VECTOR: a list of 3 numbers
SUMMARY_CONTRACT = {"scenario": str, "controller": str, "package_version": str, "drake_version": str,
                  "nominal_duration_s": NUMBER, "trials": list}
TRIAL_CONTRACT = {
    "trial": int, "completed": bool, "succeeded": bool, "failed_criteria": list, "duration_s": NUMBER,
    "tracking_error_rms_m": NUMBER, "tracking_error_max_m": NUMBER, "force_error_rms_N": (*NUMBER, None),
    "force_error_max_N": (*NUMBER, None), "stiffness_mean_N_m": NUMBER, "peak_force_N": NUMBER,
    "peak_acceleration_m_s2": NUMBER, "peak_jerk_m_s3": NUMBER, "time_in_transition_s": NUMBER, "mode_count": int,
    "modes": list, "contacts": list, "wall_time_s": NUMBER, "real_time_factor": NUMBER}
MODE_CONTRACT = {"t": NUMBER, "position": VECTOR, "mode": int, "new": bool, "confidence": NUMBER,
               "runner_up_confidence": NUMBER}
CONTACT_CONTRACT = {"name": str, "kind": str, "detected": bool, "discovered": bool, "moved": bool,
                  "t": (*NUMBER, None), "measured_position": (VECTOR, None), "estimate_mean": VECTOR,
                  "estimate_std": VECTOR, "impact_force_N": (*NUMBER, None),
                  "approach_velocity_m_s": (*NUMBER, None)}


def _is(value: Any, kind) -> bool:
    """Whether a JSON value is of `kind`: a type (bool only for bool, a number only if finite),
    VECTOR or None (null)."""
    if kind is None:
        return value is None
    if kind == VECTOR:
        return isinstance(value, list) and len(value) == 3 and all(_is(v, float) or _is(v, int) for v in value)
    if isinstance(value, bool) or kind is bool:
        return isinstance(value, bool) and kind is bool
    return isinstance(value, kind) and not (isinstance(value, float) and not math.isfinite(value))


def _type_problem(value: Any, kinds) -> str | None:
    """Why `value` is none of `kinds` (one kind or a tuple of them), or None."""
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    if any(_is(value, kind) for kind in kinds):
        return None
    names = ["null" if k is None else k if isinstance(k, str) else k.__name__ for k in kinds]
    return f"{value!r} is not {' or '.join(names)}"


def _entry_problems(entry: Any, fields: Mapping[str, Any], where: str, flagged: Sequence[str] = ()) -> list[str]:
    """`flagged`: the fields that may be null, their number having been non-finite (NON_FINITE)."""
    if not isinstance(entry, dict):
        return [f"{where}: not an object"]
    problems = [f"{where}.{name}: missing" for name in fields if name not in entry]
    problems += [f"{where}.{name}: {why}" for name, kinds in fields.items() if name in entry
                 if not (entry[name] is None and name in flagged) and (why := _type_problem(entry[name], kinds))]
    return problems


def contract_problems(summary: Any) -> list[str]:
    """Every way `summary` (a summary.json's content) breaks the results contract: a field missing
    or of the wrong type (non-finite numbers included), a contact of unknown kind, a failed
    criterion that is not a string. Empty: it holds."""
    problems = _entry_problems(summary, SUMMARY_CONTRACT, "summary")
    for i, trial in enumerate(summary.get("trials", []) if isinstance(summary, dict) else []):
        where = f"trials[{i}]"
        flagged = trial.get(NON_FINITE) if isinstance(trial, dict) else None
        flagged = flagged if isinstance(flagged, list) else []
        problems += _entry_problems(trial, TRIAL_CONTRACT, where, flagged)
        if not isinstance(trial, dict):
            continue
        for key, fields in (("modes", MODE_CONTRACT), ("contacts", CONTACT_CONTRACT)):
            for j, item in enumerate(trial.get(key) or []):
                inner = [p.removeprefix(f"{key}[{j}].") for p in flagged if p.startswith(f"{key}[{j}].")]
                problems += _entry_problems(item, fields, f"{where}.{key}[{j}]", inner)
        problems += [f"{where}.contacts[{j}].kind: {c.get('kind')!r} is not one of {CONTACT_KINDS}"
                     for j, c in enumerate(trial.get("contacts") or [])
                     if isinstance(c, dict) and c.get("kind") not in CONTACT_KINDS]
        problems += [f"{where}.failed_criteria[{j}]: {c!r} is not a string"
                     for j, c in enumerate(trial.get("failed_criteria") or []) if not isinstance(c, str)]
    return problems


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
