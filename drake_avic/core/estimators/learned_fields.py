"""Exact checks of a learned state's fields as JSON gives them back (learned_state.json).

JSON's numbers come back as int or float, but Python also takes True for 1 and numpy reads the
string "NaN" or "1.0" as a float: a learned state is read through `numbers` and `count`, which
take only what a run writes, and raise `FieldError` naming the field (its path in the part) and
what is wrong with it, e.g. `models[1].n_components: 13 is above the cap 12`.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


class FieldError(ValueError):
    """A learned state's field that is not what a run writes: `field` (its path) and `reason`."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field, self.reason = field, reason

    def under(self, prefix: str) -> FieldError:
        """The same error with the field's path under `prefix` (a part, a row)."""
        return FieldError(f"{prefix}.{self.field}" if prefix else self.field, self.reason)


def is_number(value: Any) -> bool:
    """A JSON number: int or float, not a bool (True == 1 in Python), not a string (a numpy
    number too: a state handed over in process)."""
    return type(value) in (int, float) or isinstance(value, (np.floating, np.integer))


def numbers(value: Any, field: str, shape: tuple[int, ...] | None = None, unset: bool = False) -> np.ndarray:
    """`value` (a number, or nested lists of numbers) as a float array of `shape` (if given);
    null is NaN where `unset`. FieldError for anything else: a bool, a string, an object, ragged
    lists, another shape."""
    if isinstance(value, np.ndarray):            # already read (an upgraded state)
        array = value.astype(float)
        if shape is not None and array.shape != tuple(shape):
            raise FieldError(field, f"has shape {array.shape}, not {tuple(shape)}")
        return array
    _check_leaves(value, field, unset)
    try:
        array = np.asarray(_nan_for_null(value) if unset else value, dtype=float)
    except ValueError:               # ragged nested lists
        raise FieldError(field, "is not an array of one shape") from None
    if shape is not None and array.shape != tuple(shape):
        raise FieldError(field, f"has shape {array.shape}, not {tuple(shape)}")
    return array


def _check_leaves(value: Any, field: str, unset: bool) -> None:
    if isinstance(value, list):
        for i, v in enumerate(value):
            _check_leaves(v, f"{field}[{i}]", unset)
    elif value is None:
        if not unset:
            raise FieldError(field, "is null, not a number")
    elif not is_number(value):
        raise FieldError(field, f"{value!r} is a {_json_type(value)}, not a number")


def _nan_for_null(value: Any) -> Any:
    if isinstance(value, list):
        return [_nan_for_null(v) for v in value]
    return math.nan if value is None else value


def _json_type(value: Any) -> str:
    return {bool: "boolean", str: "string", dict: "object"}.get(type(value), type(value).__name__)


def count(value: Any, field: str, cap: int | None = None, low: int = 0) -> int:
    """`value` (a number as JSON gives it back, or an element of a float array) as a whole
    number in [low, cap]; FieldError otherwise."""
    if not is_number(value):
        raise FieldError(field, f"{value!r} is a {_json_type(value)}, not a number")
    if not math.isfinite(value) or value != int(value):
        raise FieldError(field, f"{_shown(value)} is not a whole number")
    if value < low:
        raise FieldError(field, f"{_shown(value)} is " + ("negative" if low == 0 else f"below {low}"))
    if cap is not None and value > cap:
        raise FieldError(field, f"{_shown(value)} is above the cap {cap}")
    return int(value)


def flag(value: Any, field: str) -> bool:
    """A 0/1 flag of a float array (1.0: set)."""
    if value not in (0.0, 1.0) or isinstance(value, (bool, str)):
        raise FieldError(field, f"{_shown(value)} is not 0 or 1")
    return bool(value)


def non_negative(values: np.ndarray, field: str) -> None:
    """Every element of `values` at least 0 (a support, a count, a variance)."""
    bad = np.flatnonzero(~(np.asarray(values, dtype=float).ravel() >= 0))
    if bad.size:
        index = np.unravel_index(bad[0], np.shape(values)) if np.ndim(values) else ()
        where = "".join(f"[{int(i)}]" for i in index)
        raise FieldError(f"{field}{where}", f"{_shown(np.asarray(values).ravel()[bad[0]])} is negative")


def _shown(value: Any) -> str:
    """A number as the message shows it: 13 for 13.0, a float as repr, cut short."""
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and value == int(value) \
            and abs(value) < 1e15:
        return str(int(value))
    text = repr(float(value)) if isinstance(value, np.floating) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
