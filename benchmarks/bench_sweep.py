"""Benchmark the sweep engine: a 16-cell sweep on 1 and on 2 Ray workers (issue 13's target:
2 workers ≤ 0.6x the time of 1), and the sweep's own overhead.

Cells: `wall_friction` with constant stiffness, wall friction 0.3, 0.6, 0.9, 1.2 x 4 seeds
(4.7 s of simulation each). Each sweep is timed whole (Ray start to the last table write);
its overhead is that wall time minus the cells' own wall times divided by the workers. The
machine's own parallel capacity is measured beside it: a CPU-bound loop in one process, then
in two processes at once (1.0: two independent cores). Numbers are printed, never asserted.

    python benchmarks/bench_sweep.py [--repeats 2] [--cells-per-axis 4]
"""
from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path

from drake_avic.experiments import sweep
from drake_avic.io.resources import builtin_diagrams


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t0


def parallel_capacity(n: int = 30_000_000) -> float:
    """Wall time of the loop in two processes at once ÷ alone (1.0: two independent cores)."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        pool.map(_spin, [1000, 1000])                       # both processes up
        alone = pool.apply(_spin, (n,))
        t0 = time.perf_counter()
        pool.map(_spin, [n, n], chunksize=1)
        together = time.perf_counter() - t0
    return together / alone


def one_sweep(workers: int, frictions: list[str], seeds: int) -> dict:
    path = builtin_diagrams()["wall_friction"]
    spec = sweep.plan_sweep(path.read_text(), str(path), [f"obstacles[0].friction={','.join(frictions)}"],
                            seeds=seeds, controllers=["impedance"], trials=1,
                            overrides=["controller.impedance_gains=max",
                                       "controller.stiffness_max=[400, 400, 400, 150, 150, 150]"])
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rows = sweep.run_sweep(Path(out), spec, workers=workers)
        wall = time.perf_counter() - t0
    cells = {r["cell"]: float(r["cell_wall_time_s"]) for r in rows}
    assert len(cells) == len(spec.cells) and all(r["status"] == "ok" for r in rows), rows
    busy = sum(cells.values())
    return {"wall_s": wall, "cells": len(cells), "cell_median_s": statistics.median(cells.values()),
            "overhead_s": wall - busy / workers}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2, help="sweeps per worker count, interleaved")
    parser.add_argument("--cells-per-axis", type=int, default=4, help="frictions and seeds (cells: its square)")
    args = parser.parse_args()
    logging.getLogger("drake_avic").setLevel(logging.WARNING)
    n = args.cells_per_axis
    frictions = [f"{0.3 * (k + 1):.1f}" for k in range(n)]
    print(f"machine: two CPU-bound processes at once take {parallel_capacity():.2f}x the time of one")
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for r in range(args.repeats):
        for workers in (2, 1) if r % 2 else (1, 2):
            result = one_sweep(workers, frictions, n)
            runs[workers].append(result)
            print(f"  {workers} worker(s): {result['cells']} cells in {result['wall_s']:.1f} s "
                  f"(a cell {result['cell_median_s']:.1f} s median; overhead {result['overhead_s']:.1f} s)")
    one, two = (statistics.median(x["wall_s"] for x in runs[w]) for w in (1, 2))
    print(f"sweep of {n * n} cells: 1 worker {one:.1f} s, 2 workers {two:.1f} s, ratio {two / one:.2f} "
          f"(target ≤ 0.6); overhead with 2 workers {statistics.median(x['overhead_s'] for x in runs[2]):.1f} s "
          f"(target < 10 s)")
    print(f"capacity again: {parallel_capacity():.2f}x")


if __name__ == "__main__":
    main()
