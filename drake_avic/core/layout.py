"""Named, fixed-size layouts of a flat float vector (numpy only).

A law's per-trial memory and its learned state, and an IGMM's state, are one
flat float64 vector each, so that a Drake discrete state group can hold them
and a Context clone carries them. A `Layout` names the parts of such a vector
(each a slice, reshaped to its shape) and gives its size; `view(buffer, name)`
is a view, so a law updates the host's next-state buffer in place.
"""
from __future__ import annotations

from math import prod
from typing import Mapping

import numpy as np

Shape = int | tuple[int, ...]


class Layout:
    """Ordered parts name -> shape of one flat vector; a part can itself be a `Layout`."""

    def __init__(self, parts: Mapping[str, Shape | "Layout"]) -> None:
        self.parts: dict[str, tuple[int, ...] | Layout] = {}
        self.slices: dict[str, slice] = {}
        self._reshape: dict[str, tuple[int, ...] | None] = {}    # None: the flat slice is the view
        start = 0
        for name, shape in parts.items():
            if isinstance(shape, Layout):
                size = shape.size
            else:
                shape = (shape,) if isinstance(shape, int) else tuple(shape)
                size = prod(shape)
            self.parts[name] = shape
            self.slices[name] = slice(start, start + size)
            self._reshape[name] = shape if isinstance(shape, tuple) and len(shape) > 1 else None
            start += size
        self.size = start

    def view(self, buffer: np.ndarray, name: str) -> np.ndarray:
        """The part `name` of `buffer` (a view, in its shape; a nested layout's part: flat)."""
        part = buffer[self.slices[name]]
        shape = self._reshape[name]
        return part if shape is None else part.reshape(shape)

    def as_dict(self, buffer: np.ndarray) -> dict[str, np.ndarray]:
        """Every part of `buffer` by name (copies; nested layouts flattened as `outer.inner`)."""
        out = {}
        for name, shape in self.parts.items():
            part = self.view(buffer, name)
            if isinstance(shape, Layout):
                out.update({f"{name}.{k}": v for k, v in shape.as_dict(part).items()})
            else:
                out[name] = part.copy()
        return out

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"Layout({', '.join(f'{k}={v}' for k, v in self.parts.items())})"


EMPTY = Layout({})
