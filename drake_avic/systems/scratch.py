"""Scratch values kept per Context: a cache entry with no prerequisites whose calculation does
nothing (Drake's idiom for a scratch plant Context, as `InverseDynamics` and
`InverseDynamicsController` keep theirs).

A system that computes kinematics on its own MultibodyPlant needs a plant Context to compute
on. As an attribute of the system it would be written by every callback, shared by every
Context of the system (two Contexts advanced interleaved, or in two threads, would compute on
each other's positions) and invisible to the purity test. As a cache entry whose prerequisites
are `nothing_ticket()` it is allocated with each Context and cloned with it (pydrake's
`Value[object]` clones by `copy.deepcopy`); nothing invalidates it and its calculation leaves
the value as allocated. A callback fetches it with `scratch` and writes what it reads (the
positions, ...) before reading it.

The fetch is `entry.EvalAbstract(context).get_mutable_value()`, not Drake's C++ form
`get_mutable_cache_entry_value(context).GetMutableValueOrThrow()`: the same object (this
Context's), but in the control loop it costs about 2.5 µs a tick where the C++ form's pybind
path costs about 8 µs (and `Eval`, 5 µs), measured against an attribute on the same ticks. An
Eval marks the entry up to date; no other entry or port depends on it, so writing into the
value is seen by no one else, and it also works with caching disabled or the cache frozen.
No Context or array is allocated per tick.
"""
from __future__ import annotations

from typing import Callable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import CacheEntry, LeafSystem, ValueProducer


def declare_scratch(system: LeafSystem, description: str, allocate: Callable[[], object]) -> CacheEntry:
    """A cache entry of `system` holding `allocate()` (a Python object: a plant Context, a tuple of
    scratch objects), one per Context of `system`, for `scratch` to fetch; declared with no
    prerequisites (nothing invalidates it) and a calculation that does nothing."""
    return system.DeclareCacheEntry(description, ValueProducer(
        allocate=lambda: AbstractValue.Make(allocate()), calc=ValueProducer.NoopCalc), {system.nothing_ticket()})


def scratch(entry: CacheEntry, context) -> object:
    """The scratch object of `entry` in `context`: this Context's own, to write into."""
    return entry.EvalAbstract(context).get_mutable_value()
