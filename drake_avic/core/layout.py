"""Named, fixed-size layouts of a flat float vector (numpy only).

A system's per-tick memory and its learned state (a law's, an IGMM's, the contact beliefs...)
are one flat float64 vector each, so that a Drake discrete state group holds them and a
Context clone carries them. A `Layout` names the parts of such a vector (each a slice, in its
shape) as `pydrake.common.containers.namedview` does for scalars (this floor may not import
Drake). `view(x, name)` is a view: a system updates its next-state buffer in place.
"""
from __future__ import annotations

from math import prod
from typing import Mapping, Union

import numpy as np

__all__ = ["EMPTY", "Layout"]

Shape = Union[int, tuple[int, ...]]


class Layout:
    """Ordered parts name -> shape of one flat vector: `Layout(a=3, b=(4, 2))` or
    `Layout({"a": 3, "b": (4, 2)})`; a part can itself be a `Layout` (viewed flat)."""

    def __init__(self, parts: Mapping[str, Union[Shape, "Layout"]] | None = None, /, **shapes) -> None:
        self.parts: dict[str, Union[tuple[int, ...], Layout]] = {}
        self.slices: dict[str, slice] = {}
        self._reshape: dict[str, tuple[int, ...] | None] = {}    # None: the flat slice is the view
        start = 0
        for name, shape in {**(parts or {}), **shapes}.items():
            if isinstance(shape, Layout):
                size = shape.size
            else:
                shape = (int(shape),) if isinstance(shape, (int, np.integer)) else tuple(int(n) for n in shape)
                size = prod(shape)
            self.parts[name] = shape
            self.slices[name] = slice(start, start + size)
            self._reshape[name] = shape if isinstance(shape, tuple) and len(shape) > 1 else None
            start += size
        self.size = start

    @property
    def names(self) -> list[str]:
        return list(self.parts)

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)

    def view(self, x: np.ndarray, name: str) -> np.ndarray:
        """The part `name` of x (a view, in its shape; a nested layout's part: flat)."""
        part = x[self.slices[name]]
        shape = self._reshape[name]
        return part if shape is None else part.reshape(shape)

    def set(self, x: np.ndarray, name: str, value) -> None:
        x[self.slices[name]] = np.asarray(value, dtype=float).reshape(-1)

    def as_dict(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Every part of x by name (copies; nested layouts flattened as `outer.inner`)."""
        out = {}
        for name, shape in self.parts.items():
            part = self.view(x, name)
            if isinstance(shape, Layout):
                out.update({f"{name}.{k}": v for k, v in shape.as_dict(part).items()})
            else:
                out[name] = part.copy()
        return out

    def to_dict(self, x: np.ndarray) -> dict[str, list]:
        """The named dump of x (JSON-able lists, in the parts' shapes)."""
        if len(x) != self.size:
            raise ValueError(f"expected {self.size} values, got {len(x)}")
        return {name: self.view(np.asarray(x, float), name).tolist() for name in self.parts}

    def from_dict(self, data: Mapping[str, object]) -> np.ndarray:
        """Inverse of `to_dict`: every part must be there, in its shape."""
        x = self.zeros()
        for name in self.parts:
            if name not in data:
                raise KeyError(f"missing part {name!r}")
            value = np.asarray(data[name], dtype=float)
            expected = self.view(x, name).shape
            if value.shape != expected:
                raise ValueError(f"part {name!r} has shape {value.shape}, expected {expected}")
            self.set(x, name, value)
        return x

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"Layout({', '.join(f'{k}={v}' for k, v in self.parts.items())})"


EMPTY = Layout()
