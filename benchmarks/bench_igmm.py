"""Benchmark IncrementalGMM for a 1 kHz control loop: partial_fit of one row, predict of one row.

What is measured, and how:

A stream from a slowly drifting process with the paper's feature layout,
X_t = [S_{t-1}, D_t], S = [|v_lin|, |v_rot|, |F|, |tau|], D = [|F|, |tau|]
(D = 6 features, 4 inputs, 2 outputs): the speeds follow slow sinusoids, the
wrench follows a friction-like law F = mu(t) * N + c |v_lin| with a drifting
friction coefficient mu(t), and the next wrench lags the current one
(first-order), all with sensor noise. The first `--warmup` rows train the
model untimed; then for each of `--steps` rows, `perf_counter_ns` is read
around (a) `partial_fit(row)`, (b) `predict(row[:4])`, and (c) both in
sequence (the order a controller would run them: learn the last transition,
predict the next wrench). (a), (b) and (c) are separate passes over
consecutive rows of the same stream, each on its own copy of the warmed-up
model. Reported: median and 99th percentile in microseconds, and the
component count at the end. Timings are reported, never asserted on.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from drake_avic.core.estimators.igmm import IncrementalGMM


def drifting_stream(n: int, seed: int = 0, dt: float = 1e-3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) * dt
    v_lin = 0.05 + 0.03 * np.sin(2 * np.pi * 0.2 * t) ** 2
    v_rot = 0.1 + 0.05 * np.abs(np.sin(2 * np.pi * 0.13 * t))
    mu = 0.3 + 0.1 * t / t[-1]                       # friction slowly drifts over the run
    normal = 10.0
    force = mu * normal + 20.0 * v_lin
    torque = 0.02 * force + 0.5 * v_rot
    force = force + rng.normal(0.0, 0.05, n + 1)
    torque = torque + rng.normal(0.0, 0.005, n + 1)
    v_lin = v_lin + rng.normal(0.0, 0.001, n + 1)
    v_rot = v_rot + rng.normal(0.0, 0.002, n + 1)
    S = np.column_stack([v_lin, v_rot, force, torque])[:-1]
    D = np.column_stack([force, torque])[1:]
    return np.hstack([S, D])


def timed(fn, rows) -> np.ndarray:
    out = np.empty(len(rows))
    clock = time.perf_counter_ns
    for i, row in enumerate(rows):
        t0 = clock()
        fn(row)
        out[i] = clock() - t0
    return out * 1e-3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--warmup", type=int, default=5000)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--novelty-p", type=float, default=0.01)
    ap.add_argument("--update", default="exact", choices=["exact", "engel_heinen"])
    args = ap.parse_args()

    X = drifting_stream(args.warmup + 3 * args.steps)
    std = [0.005, 0.01, 0.2, 0.005, 0.2, 0.005]        # ~ a tenth of each feature's spread
    model = IncrementalGMM(n_inputs=4, novelty_p=args.novelty_p, initial_std=std,
                           covariance_update=args.update)
    model.fit(X[: args.warmup])
    k0 = model.n_components_

    w, s = args.warmup, args.steps
    # copies over copies of the state vector (IncrementalGMM's views of its buffer do not survive
    # copy.deepcopy before igmm-accuracy's __getstate__)
    m_fit, m_pred, m_both = (IncrementalGMM.from_state(model.get_params(), model.state_.copy(), X.shape[1])
                             for _ in range(3))
    m_pred.partial_fit(X[w: w + s])                   # predict pass sees the same model state as (a)'s end
    fit_us = timed(m_fit.partial_fit, X[w: w + s])
    pred_us = timed(lambda r: m_pred.predict(r[:4]), X[w + s: w + 2 * s])

    def both(row):
        m_both.partial_fit(row)
        m_both.predict(row[:4])

    m_both.partial_fit(X[w: w + s])
    both_us = timed(both, X[w + 2 * s: w + 3 * s])

    print(f"IncrementalGMM benchmark: D=6 (4 inputs, 2 outputs), covariance_update={args.update}, "
          f"novelty_p={args.novelty_p}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
          f"{os.cpu_count()} cpus; warmup {w} rows, {s} timed calls per line")
    print(f"components after warmup: {k0}")
    print(f"{'':24s}{'median us':>12s}{'p99 us':>12s}")
    for name, arr in (("(a) partial_fit 1 row", fit_us), ("(b) predict 1 row", pred_us),
                      ("(c) both", both_us)):
        print(f"{name:24s}{np.median(arr):12.1f}{np.percentile(arr, 99):12.1f}")
    print(f"components at the end: {m_both.n_components_} "
          f"(samples seen {m_both.n_samples_seen_}, sp = {np.round(m_both.sp_, 1).tolist()})")


if __name__ == "__main__":
    main()
