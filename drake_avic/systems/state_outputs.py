"""Output ports that publish a system's discrete state: a zero-order hold, as on a real robot."""
from __future__ import annotations

from typing import Mapping

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def declare_state_outputs(system: LeafSystem, layout: Mapping[str, int],
                          initial: np.ndarray | None = None) -> tuple[object, dict[str, slice]]:
    """One discrete state holding every output of `layout` (name -> size) end to end, and an
    output port per name reading its slice. Returns (state index, slices by name)."""
    slices, start = {}, 0
    for name, size in layout.items():
        slices[name] = slice(start, start + size)
        start += size
    index = system.DeclareDiscreteState(np.zeros(start) if initial is None else np.asarray(initial, float))
    ticket = {system.discrete_state_ticket(index)}

    def reader(sl: slice):
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(index).value()[sl])
        return calc

    for name, sl in slices.items():
        system.DeclareVectorOutputPort(name, sl.stop - sl.start, reader(sl), prerequisites_of_calc=ticket)
    return index, slices
