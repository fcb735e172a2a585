"""Output ports that publish a system's discrete state: a zero-order hold, as on a real robot.

Besides one port per signal, each such system has a `SIGNALS_PORT`: the whole vector of its
signals end to end (`signal_slices` name them). The loggers record that one port, so logging
a system costs one C++ copy per sample, not a Python call per signal.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

SIGNALS_PORT = "signals"
#: What an update returns when it succeeded, built once (a new one costs about 1 µs a tick).
SUCCEEDED = EventStatus.Succeeded()


def layout_slices(layout: Mapping[str, int], start: int = 0) -> dict[str, slice]:
    """name -> size, end to end from `start`: name -> slice."""
    slices = {}
    for name, size in layout.items():
        slices[name] = slice(start, start + size)
        start += size
    return slices


def declare_slice_outputs(system: LeafSystem, slices: Mapping[str, slice], read, prerequisites: set) -> None:
    """An output port per name, copying its slice of read(context) (a flat vector)."""
    def reader(sl: slice):
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(read(context)[sl])
        return calc

    for name, sl in slices.items():
        system.DeclareVectorOutputPort(name, sl.stop - sl.start, reader(sl), prerequisites_of_calc=prerequisites)


def declare_state_outputs(system: LeafSystem, layout: Mapping[str, int],
                          initial: np.ndarray | None = None) -> tuple[object, dict[str, slice]]:
    """One discrete state holding every output of `layout` (name -> size) end to end, an
    output port per name reading its slice, and the whole state as `SIGNALS_PORT`.
    Returns (state index, slices by name)."""
    slices = layout_slices(layout)
    size = sum(layout.values())
    index = system.DeclareDiscreteState(np.zeros(size) if initial is None else np.asarray(initial, float))
    declare_slice_outputs(system, slices, lambda context: context.get_discrete_state(index).value(),
                          {system.discrete_state_ticket(index)})
    system.DeclareStateOutputPort(SIGNALS_PORT, index)
    return index, slices
