"""Named parts of a flat float vector (no Drake): the layout of a system's fixed-size memory.

A Drake discrete state is one float vector; `Layout` names its parts (each a
fixed shape) so that the numpy code reads `layout.get(x, "history_v")` and a
dump is `{name: values}`, as `pydrake.common.containers.namedview` does for
scalars (this floor may not import Drake).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence, Union

import numpy as np

__all__ = ["Layout"]

Shape = Union[int, Sequence[int]]


class Layout:
    """`Layout(a=3, b=(4, 2))`: a vector of 3 + 8 floats with the parts a (3,) and b (4, 2)."""

    def __init__(self, **shapes: Shape) -> None:
        self.shapes: dict[str, tuple[int, ...]] = {
            name: (s,) if isinstance(s, int) else tuple(int(n) for n in s) for name, s in shapes.items()}
        self.slices: dict[str, slice] = {}
        start = 0
        for name, shape in self.shapes.items():
            self.slices[name] = slice(start, start + math.prod(shape))
            start += math.prod(shape)
        self.size = start

    @property
    def names(self) -> list[str]:
        return list(self.shapes)

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)

    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        """The part `name` of x, shaped (a view: writing it writes x)."""
        return x[self.slices[name]].reshape(self.shapes[name])

    def set(self, x: np.ndarray, name: str, value) -> None:
        x[self.slices[name]] = np.asarray(value, dtype=float).reshape(-1)

    def to_dict(self, x: np.ndarray) -> dict[str, list]:
        """The named dump of x (JSON-able)."""
        if len(x) != self.size:
            raise ValueError(f"expected {self.size} values, got {len(x)}")
        return {name: self.get(np.asarray(x, float), name).tolist() for name in self.shapes}

    def from_dict(self, data: Mapping[str, object]) -> np.ndarray:
        """Inverse of `to_dict` (every part must be there, with its shape)."""
        x = self.zeros()
        for name, shape in self.shapes.items():
            if name not in data:
                raise KeyError(f"missing part {name!r}")
            value = np.asarray(data[name], dtype=float)
            if value.shape != shape:
                raise ValueError(f"part {name!r} has shape {value.shape}, expected {shape}")
            self.set(x, name, value)
        return x
