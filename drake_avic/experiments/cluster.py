"""The Ray layer every study runs on (`sweep`, `reproduce`): a local cluster on this machine by
default, or an existing cluster at an address. Each task runs in a Ray worker process (never a
fork of the driver, which may hold Meshcat or LCM threads) and builds its own diagrams: tasks
take plain data (scenario text, overrides, paths), since Drake diagrams cannot be pickled."""
from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence


@contextmanager
def session(workers: int | None = None, address: str | None = None) -> Iterator[Any]:
    """Ray for the block: joined at `address`, or a local cluster of `workers` CPUs (default: the
    machine's cores), shut down at the end. Inside a session already running (`reproduce` opens one
    for all its experiments) the block reuses it and leaves it running."""
    import ray

    if ray.is_initialized():
        yield ray
        return
    if address is not None:
        ray.init(address=address, log_to_driver=False, _node_ip_address="127.0.0.1")
    else:
        ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1")      # this machine only: never its network interface
    try:
        yield ray
    finally:
        ray.shutdown()


def imap_unordered(fn: Callable, items: Sequence, workers: int | None = None, address: str | None = None,
                   return_exceptions: bool = False) -> Iterator[tuple[int, Any]]:
    """(index, fn(item)) as the tasks finish, one CPU each. A task whose worker process dies is
    retried once (Ray's ``max_retries=1``); an exception raised by `fn` is not retried and is raised
    here, or with `return_exceptions` yielded in place of the result (a `ray.exceptions.RayError`)."""
    with session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=1)(fn)
        pending = {task.remote(item): i for i, item in enumerate(items)}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayError as exc:
                    if not return_exceptions:
                        raise
                    result = exc
                yield i, result
        finally:                      # an error, Ctrl-C or the caller stopping early: cancel the rest
            for ref in pending:
                ray.cancel(ref, force=True)


def cpus() -> int:
    """The CPUs of the running session's cluster."""
    import ray

    return int(ray.cluster_resources().get("CPU", 0))
