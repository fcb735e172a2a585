"""The IGMM's per-row arithmetic, compiled (numba; no Drake import).

`igmm.IncrementalGMM` learns one row per control tick and predicts one row per tick. In
numpy each is some eighty calls on (K, 6, 6) arrays, ~2 µs apiece, for K ≤ 12 components;
these loops do the same arithmetic in a few µs (benchmarks/bench_igmm.py). The algorithm and
its notation are the module docstring of `igmm`; only the order of floating-point sums
differs from the numpy formulation (results agree to round-off, not bit for bit).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: A novel row within this many novelty thresholds of its nearest component is that component's
#: tail and updates the components as well; one farther off only founds its own component.
TAIL_FACTOR = 2.0


@njit(cache=True)
def learn_row(x, k, ns, threshold, exact, floor, gamma_min, means, covariances, precisions, prec_ss, reg,
              logdet, logdet_ss, log_weights, weights, sp, v, lam_lb, inv_std, bad, decay, split_r, split_r2,
              split_e2, split_eq):
    """One row x for the first k components: the novelty test, then, unless x lies beyond
    TAIL_FACTOR novelty thresholds of every component, the update of every component
    (posterior, mean, rank-one covariance with Sherman–Morrison caches) and the priors.
    Returns True when x is novel for all (a component is to be created for it).
    bad[j] is set where component j's caches must be rebuilt (floor, denominator, non-finite).
    Before its update, each component's split statistics take the row in with its posterior
    (the residual of its regression, times the standardised squared inputs); after it, every
    sp decays by `decay`."""
    d = x.shape[0]
    diff = np.empty((k, d))
    u = np.empty((k, d))
    d2 = np.empty(k)
    nearest = math.inf
    for j in range(k):
        for i in range(d):
            diff[j, i] = x[i] - means[j, i]
        total = 0.0
        for i in range(d):
            acc = 0.0
            for m in range(d):
                acc += precisions[j, i, m] * diff[j, m]
            u[j, i] = acc
            total += diff[j, i] * acc
        d2[j] = total
        nearest = min(nearest, total)
    logp = np.empty(k)
    top = -math.inf
    for j in range(k):
        logp[j] = log_weights[j] - 0.5 * (logdet[j] + d2[j])
        top = max(top, logp[j])
    norm = 0.0
    for j in range(k):
        logp[j] = math.exp(logp[j] - top)
        norm += logp[j]
    posterior = logp                                       # in place: each component's posterior
    for j in range(k):
        posterior[j] /= norm
    no = d - ns
    for j in range(k):
        post = posterior[j]
        split_r[j] += post
        split_r2[j] += post * post
        for o in range(no):
            e = diff[j, ns + o]
            for i in range(ns):
                e -= reg[j, o, i] * diff[j, i]
            split_e2[j, o] += post * e * e
            for i in range(ns):
                split_eq[j, o, i] += post * e * (diff[j, i] * diff[j, i] / covariances[j, i, i] - 1.0)
    novel = nearest > threshold
    if nearest > TAIL_FACTOR * threshold:
        for j in range(k):
            sp[j] *= decay                                 # the row ages the evidence all the same
        return True
    us = np.empty(ns)
    sp_total = 0.0
    for j in range(k):
        post = posterior[j]
        v[j] += 1.0
        sp[j] += post
        w = post / sp[j]                                   # <= 1/2
        sp[j] *= decay
        sp_total += sp[j]
        om = 1.0 - w
        a = w if exact else w * om - w * w / om
        for i in range(d):
            means[j, i] += w * diff[j, i]
        gamma = 1.0 + a * d2[j]
        ag = a / gamma
        for i in range(d):
            for m in range(d):
                covariances[j, i, m] = om * (covariances[j, i, m] + a * (diff[j, i] * diff[j, m]))
                precisions[j, i, m] = (precisions[j, i, m] - ag * (u[j, i] * u[j, m])) / om
        quad = 0.0
        for i in range(ns):
            acc = 0.0
            for m in range(ns):
                acc += prec_ss[j, i, m] * diff[j, m]
            us[i] = acc
            quad += diff[j, i] * acc
        gamma_s = 1.0 + a * quad
        ags = a / gamma_s
        for i in range(ns):
            for m in range(ns):
                prec_ss[j, i, m] = (prec_ss[j, i, m] - ags * (us[i] * us[m])) / om
        lom = math.log(om)
        logdet[j] += d * lom + math.log(max(gamma, gamma_min))
        logdet_ss[j] += ns * lom + math.log(max(gamma_s, gamma_min))
        for i in range(d - ns):                            # C_DS C_SS^-1
            for m in range(ns):
                acc = 0.0
                for r in range(ns):
                    acc += covariances[j, ns + i, r] * prec_ss[j, r, m]
                reg[j, i, m] = acc
        lb = om * lam_lb[j]
        if not exact:
            en2 = 0.0
            for i in range(d):
                en2 += (diff[j, i] * inv_std[i]) ** 2
            lb += min(a * om, 0.0) * en2
        lam_lb[j] = lb
        bad[j] = (lb < floor or not math.isfinite(logdet[j] + logdet_ss[j])
                  or (not exact and (gamma < gamma_min or gamma_s < gamma_min)))
    for j in range(k):
        weights[j] = sp[j] / sp_total
        log_weights[j] = math.log(weights[j])
    return novel


@njit(cache=True)
def regress_row(s, k, means, prec_ss, logdet_ss, log_weights, reg, out):
    """Gaussian mixture regression E[D | S = s] of the first k components into out
    (`eq:w1-fmodel_function`); where every responsibility underflows, the nearest
    component by Mahalanobis distance answers alone."""
    ns, n_out = s.shape[0], out.shape[0]
    diff = np.empty((k, ns))
    d2 = np.empty(k)
    logh = np.empty(k)
    top = -math.inf
    for j in range(k):
        for i in range(ns):
            diff[j, i] = s[i] - means[j, i]
        total = 0.0
        for i in range(ns):
            acc = 0.0
            for m in range(ns):
                acc += prec_ss[j, i, m] * diff[j, m]
            total += diff[j, i] * acc
        d2[j] = total
        logh[j] = log_weights[j] - 0.5 * (logdet_ss[j] + total)
        top = max(top, logh[j])
    if not math.isfinite(top):
        best, nearest = 0, math.inf
        for j in range(k):
            if math.isfinite(d2[j]) and d2[j] < nearest:
                best, nearest = j, d2[j]
        for j in range(k):
            logh[j] = 0.0 if j == best else -math.inf
        top = 0.0
    norm = 0.0
    for j in range(k):
        logh[j] = math.exp(logh[j] - top)
        norm += logh[j]
    out[:] = 0.0
    for j in range(k):
        h = logh[j] / norm
        for i in range(n_out):
            acc = means[j, ns + i]
            for m in range(ns):
                acc += reg[j, i, m] * diff[j, m]
            out[i] += h * acc


# The flat entry points take the whole state vector and the start of each part (in
# `FLAT_PARTS` order): slicing inside the compiled code costs nothing, where a Python caller
# would make some twenty array views per tick.
FLAT_PARTS = ("means", "covariances", "precisions", "prec_ss", "reg", "logdet", "logdet_ss",
              "log_weights", "weights", "sp", "v", "lam_lb", "inv_std", "data_mean", "data_m2",
              "split_r", "split_r2", "split_e2", "split_eq")
_SP, _V = FLAT_PARTS.index("sp"), FLAT_PARTS.index("v")


@njit(cache=True)
def _flat_parts(buf, start, K, d, ns):
    no = d - ns
    sizes = (K * d, K * d * d, K * d * d, K * ns * ns, K * no * ns, K, K, K, K, K, K, K, d, d, d,
             K, K, K * no, K * no * ns)
    p = [buf[start[i]:start[i] + sizes[i]] for i in range(19)]
    return (p[0].reshape((K, d)), p[1].reshape((K, d, d)), p[2].reshape((K, d, d)),
            p[3].reshape((K, ns, ns)), p[4].reshape((K, no, ns)), p[5], p[6], p[7], p[8], p[9],
            p[10], p[11], p[12], p[13], p[14], p[15], p[16], p[17].reshape((K, no)),
            p[18].reshape((K, no, ns)))


@njit(cache=True)
def track_spread(x, n, data_mean, data_m2):
    """Welford's running mean and sum of squared deviations of the rows, x being the n-th."""
    for i in range(x.shape[0]):
        delta = x[i] - data_mean[i]
        data_mean[i] += delta / n
        data_m2[i] += delta * (x[i] - data_mean[i])


@njit(cache=True)
def learn_row_flat(buf, start, K, x, n, k, ns, threshold, exact, floor, gamma_min, decay, bad):
    """`track_spread` (x the n-th row), then `learn_row`, on the state vector `buf` whose parts
    begin at `start`."""
    (means, covariances, precisions, prec_ss, reg, logdet, logdet_ss, log_weights, weights, sp, v,
     lam_lb, inv_std, data_mean, data_m2, split_r, split_r2, split_e2, split_eq) = _flat_parts(
        buf, start, K, x.shape[0], ns)
    track_spread(x, n, data_mean, data_m2)
    return learn_row(x, k, ns, threshold, exact, floor, gamma_min, means, covariances, precisions,
                     prec_ss, reg, logdet, logdet_ss, log_weights, weights, sp, v, lam_lb, inv_std, bad,
                     decay, split_r, split_r2, split_e2, split_eq)


@njit(cache=True)
def regress_row_flat(buf, start, K, d, s, k, out):
    """`regress_row` on the state vector `buf` whose parts begin at `start`."""
    means, _, _, prec_ss, reg, _, logdet_ss, log_weights, _, _, _, _, _, _, _, _, _, _, _ = _flat_parts(
        buf, start, K, d, s.shape[0])
    regress_row(s, k, means, prec_ss, logdet_ss, log_weights, reg, out)


@njit(cache=True)
def count_prunable(buf, start, k, v_min, sp_min):
    """How many of the k components are due for pruning (age v > v_min, sp < sp_min)."""
    sp, v = buf[start[_SP]:start[_SP] + k], buf[start[_V]:start[_V] + k]
    count = 0
    for j in range(k):
        if v[j] > v_min and sp[j] < sp_min:
            count += 1
    return count


# What `learn_row_step` and `finish_row` leave to a bound model (igmm._rare_steps), in this order:
# a rebuild of every cache or of the `bad` ones, a new component for x; then pruning, a split test.
NOVEL, REFRESH, BAD, PRUNE, SPLIT = 1, 2, 4, 8, 16


@njit(cache=True)
def finish_row(buf, start, v_min, sp_min, split_every):
    """After a row: PRUNE when some but not all components are due for pruning, plus SPLIT when
    the row completes a window of `split_every` rows (its counter, the state's last double,
    advanced)."""
    k = int(buf[1])
    status = 0
    if k > 1:
        due = count_prunable(buf, start, k, v_min, sp_min)
        if 0 < due < k:
            status |= PRUNE
    if split_every:
        buf[buf.shape[0] - 1] += 1.0
        if buf[buf.shape[0] - 1] >= split_every:
            status |= SPLIT
    return status


@njit(cache=True)
def learn_row_step(buf, start, x, bad, K, ns, exact, floor, gamma_min, decay, refresh_every, v_min, sp_min,
                   split_every):
    """One row x into a state with components: counted, learned (`learn_row_flat`), the counter
    of cache rebuilds advanced; then `finish_row` unless a bound model must first rebuild caches
    (REFRESH, BAD: the `bad` ones) or add a component (NOVEL). Returns those steps' flags."""
    buf[2] += 1.0                                             # n_samples_seen
    status = NOVEL if learn_row_flat(buf, start, K, x, buf[2], int(buf[1]), ns, buf[4], exact, floor, gamma_min,
                                     decay, bad) else 0
    buf[3] += 1.0                                             # updates since the last rebuild
    if buf[3] >= refresh_every:
        return status | REFRESH
    for j in range(int(buf[1])):
        if bad[j]:
            return status | BAD
    return status if status else finish_row(buf, start, v_min, sp_min, split_every)


@njit(cache=True)
def learn_and_regress_step(buf, start, x, bad, s, out, K, ns, exact, floor, gamma_min, decay, refresh_every, v_min,
                           sp_min, split_every):
    """`learn_row_step` of x, then, when it leaves nothing to a bound model (0), the regression of
    s into out (`regress_row_flat`): the control tick's model step in one call."""
    status = learn_row_step(buf, start, x, bad, K, ns, exact, floor, gamma_min, decay, refresh_every, v_min, sp_min,
                            split_every)
    if status == 0:
        regress_row_flat(buf, start, K, x.shape[0], s, int(buf[1]), out)
    return status
