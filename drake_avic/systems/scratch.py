"""Scratch values kept per Context: a cache entry that is never computed (Drake's idiom for a
scratch plant Context, as `InverseDynamics` and `InverseDynamicsController` keep theirs).

A system that computes kinematics on its own MultibodyPlant needs a plant Context to compute
on. As an attribute of the system it would be written by every callback, shared by every
Context of the system (two Contexts advanced interleaved, or in two threads, would compute on
each other's positions) and invisible to the purity test. As a cache entry whose prerequisites
are `nothing_ticket()` it is allocated with each Context, cloned with it (pydrake's
`Value[object]` clones by `copy.deepcopy`), and never invalidated nor recomputed: a callback
fetches it with `scratch` and writes what it reads (the positions, ...) before reading it.

It costs about 2 µs a fetch (two pybind calls), and nothing is allocated per tick.
"""
from __future__ import annotations

from typing import Callable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import CacheEntry, LeafSystem, ValueProducer


def declare_scratch(system: LeafSystem, description: str, allocate: Callable[[], object]) -> CacheEntry:
    """A cache entry of `system` holding `allocate()` (a Python object: a plant Context, a tuple of
    scratch objects), one per Context of `system`. Read it with `scratch`, never `Eval` it."""
    return system.DeclareCacheEntry(description, ValueProducer(
        allocate=lambda: AbstractValue.Make(allocate()), calc=ValueProducer.NoopCalc), {system.nothing_ticket()})


def scratch(entry: CacheEntry, context) -> object:
    """The scratch object of `entry` in `context` (this Context's own; mutable). It is never up
    to date (nothing computes it), which `GetMutableValueOrThrow` requires."""
    return entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
