"""How close IncrementalGMM's one-pass learning gets to scikit-learn's batch EM (numbers printed).

What is measured, and how:

Stationary streams with 4 inputs and 2 outputs (rows [S, D], i.i.d. draws from a fixed
mixture of regimes, each with a nonlinear output map), built with fixed seeds:

* `regimes6d`: three regimes in R^4 with inputs of different magnitudes (unit scales
  1, 0.1, 10, 1 for S and 5, 0.5 for D) and smooth nonlinear maps (sin, products,
  squares, tanh, exp), noise 2-5 % of each output's scale.
* `contact`: the forward model's own features, X_t = [S_{t-1}, D_t] with
  S = [|v_lin|, |v_rot|, |F|, |tau|] and D the next [|F|, |tau|] (forward_model.state_features),
  in three contact regimes (free motion: sensor noise only; sliding with Stribeck friction
  under a varying normal force; viscous drag), the next wrench relaxing towards the
  regime's law; divided by forward_model.FEATURE_SCALE as the controller does.

For each stream the model is fed `n_train` rows one at a time (`partial_fit(row)`, as the
controller does), and scikit-learn's GaussianMixture (full covariances, k-means initialisation) is
fitted on the same rows, with the number of components BIC picks among 1..12 (a batch
model as good as the data support; with a fixed count the reference would be arbitrary).
Both are scored on `n_test` fresh rows of the same stream:

* log-likelihood per sample (`score`), and the gap EM - IGMM in nats/sample;
* GMR prediction of D given S (IncrementalGMM.predict; forward_model.gmr_predict for EM):
  RMSE per output divided by that output's standard deviation, root-mean-squared over the
  outputs (so both outputs count whatever their units), and the ratio IGMM / EM.

Models: `IncrementalGMM(n_inputs=4)` with its constructor defaults, and (on `contact`) the
forward model's own configuration (`IGMMParams`, as forward_model.IncrementalForwardModel).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import asdict

import numpy as np
from sklearn.mixture import GaussianMixture

from drake_avic.core.estimators.forward_model import FEATURE_SCALE, gmr_predict
from drake_avic.core.estimators.igmm import IGMMParams, IncrementalGMM

N_INPUTS = 4


def regimes6d(n: int, seed: int) -> np.ndarray:
    """Three regimes in R^4 -> R^2 with nonlinear maps; features of different magnitudes."""
    rng = np.random.default_rng(seed)
    labels = rng.choice(3, size=n, p=[0.45, 0.35, 0.2])
    means = np.array([[0.0, 0.0, 0.0, 0.0], [2.5, -1.5, 1.0, 2.0], [-2.0, 2.0, -2.5, 0.5]])
    spread = np.array([[0.8, 0.6, 0.7, 0.5], [0.5, 0.7, 0.6, 0.8], [0.6, 0.5, 0.5, 0.7]])
    z = means[labels] + spread[labels] * rng.normal(size=(n, 4))
    z[:, 1] += 0.5 * (z[:, 0] - means[labels, 0])                 # correlated inputs
    out = np.empty((n, 2))
    for k, (f, g) in enumerate((
            (lambda s: np.sin(1.5 * s[:, 0]) + 0.5 * s[:, 1] ** 2, lambda s: 0.6 * s[:, 2] * s[:, 3]),
            (lambda s: np.exp(0.6 * (s[:, 0] - 2.5)) - s[:, 2], lambda s: np.cos(s[:, 1]) + 0.5 * s[:, 3]),
            (lambda s: 0.5 * s[:, 0] * s[:, 1], lambda s: np.tanh(2.0 * (s[:, 2] + 2.5)) + 0.25 * s[:, 3] ** 2))):
        sel = labels == k
        out[sel, 0], out[sel, 1] = f(z[sel]), g(z[sel])
    out += rng.normal(0.0, [0.05, 0.04], (n, 2))
    return np.hstack([z * [1.0, 0.1, 10.0, 1.0], out * [5.0, 0.5]])


def contact(n: int, seed: int) -> np.ndarray:
    """Forward-model rows [|v|, |w|, |F|, |tau|, |F'|, |tau'|] / FEATURE_SCALE in three contact regimes."""
    rng = np.random.default_rng(seed)
    labels = rng.choice(3, size=n, p=[0.3, 0.4, 0.3])
    v = np.abs(rng.normal(0.05, 0.025, n))
    w = np.abs(rng.normal(0.08, 0.04, n))
    normal = rng.uniform(5.0, 15.0, n)
    law_f = np.where(labels == 0, 0.0, np.where(
        labels == 1, normal * (0.25 + 0.2 * np.exp(-(v / 0.02) ** 2)) + 8.0 * v,  # Stribeck + viscous
        40.0 * v + 150.0 * v ** 2))                                                 # drag
    law_t = np.where(labels == 0, 0.0, 0.03 * law_f + np.where(labels == 1, 0.4, 1.5) * w)
    noise_f, noise_t = np.where(labels == 0, 0.1, 0.3), np.where(labels == 0, 0.01, 0.03)
    f = np.abs(law_f + noise_f * rng.normal(size=n) + 0.5 * (labels > 0) * rng.normal(size=n))
    t = np.abs(law_t + noise_t * rng.normal(size=n) + 0.05 * (labels > 0) * rng.normal(size=n))
    f_next = np.abs(f + 0.3 * (law_f - f) + noise_f * rng.normal(size=n))
    t_next = np.abs(t + 0.3 * (law_t - t) + noise_t * rng.normal(size=n))
    return np.column_stack([v, w, f, t, f_next, t_next]) / FEATURE_SCALE


STREAMS = {"regimes6d": regimes6d, "contact": contact}
FORWARD_MODEL_PARAMS = asdict(IGMMParams())


def fit_em(X: np.ndarray, max_components: int = 12, seed: int = 0, n_components: int | None = None):
    """scikit-learn's batch EM: BIC's choice among 1..max_components (or `n_components`)."""
    counts = [n_components] if n_components else range(1, max_components + 1)
    best = None
    for k in counts:
        gm = GaussianMixture(n_components=k, covariance_type="full", n_init=1, random_state=seed).fit(X)
        bic = gm.bic(X)
        if best is None or bic < best[0]:
            best = (bic, gm)
    return best[1]


def fit_igmm(X: np.ndarray, **params) -> IncrementalGMM:
    """IncrementalGMM fed one row per call, as the controller does."""
    model = IncrementalGMM(n_inputs=N_INPUTS, **params)
    for x in X:
        model.partial_fit(x)
    return model


def prediction_error(pred: np.ndarray, D: np.ndarray) -> float:
    """RMSE per output over that output's standard deviation, RMS over outputs."""
    return float(np.sqrt(np.mean(((pred - D) / D.std(axis=0)) ** 2)))


def compare(model: IncrementalGMM, em: GaussianMixture, X_test: np.ndarray) -> dict:
    S, D = X_test[:, :N_INPUTS], X_test[:, N_INPUTS:]
    ll_igmm, ll_em = model.score(X_test), em.score(X_test)
    e_igmm = prediction_error(model.predict(S), D)
    e_em = prediction_error(gmr_predict(em.weights_, em.means_, em.covariances_, N_INPUTS, S), D)
    return {"loglik_igmm": ll_igmm, "loglik_em": ll_em, "gap": ll_em - ll_igmm,
            "rmse_igmm": e_igmm, "rmse_em": e_em, "ratio": e_igmm / e_em,
            "k_igmm": model.n_components_, "k_em": em.n_components}


def evaluate(stream: str, seed: int = 0, n_train: int = 6000, n_test: int = 4000, em=None,
             **params) -> dict:
    """The comparison on one stream (`em`: a fitted reference, else BIC's choice)."""
    X = STREAMS[stream](n_train + n_test, seed)
    X_train, X_test = X[:n_train], X[n_train:]
    if em is None:
        em = fit_em(X_train, seed=seed)
    t0 = time.perf_counter()
    model = fit_igmm(X_train, **params)
    out = compare(model, em, X_test)
    out["fit_s"] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--n-train", type=int, default=6000)
    ap.add_argument("--n-test", type=int, default=4000)
    args = ap.parse_args()
    configs = [("regimes6d", "defaults", {}), ("contact", "defaults", {}),
               ("contact", "IGMMParams", FORWARD_MODEL_PARAMS)]
    print(f"{'stream':10s} {'model':11s} {'seed':>4s} {'K igmm':>6s} {'K em':>5s} {'ll igmm':>8s} "
          f"{'ll em':>8s} {'gap':>6s} {'rmse igmm':>9s} {'rmse em':>8s} {'ratio':>6s} {'fit s':>6s}")
    ems = {}
    for stream, name, params in configs:
        for seed in args.seeds:
            key = (stream, seed)
            if key not in ems:
                X = STREAMS[stream](args.n_train + args.n_test, seed)
                ems[key] = fit_em(X[: args.n_train], seed=seed)
            r = evaluate(stream, seed, args.n_train, args.n_test, em=ems[key], **params)
            print(f"{stream:10s} {name:11s} {seed:4d} {r['k_igmm']:6d} {r['k_em']:5d} {r['loglik_igmm']:8.2f} "
                  f"{r['loglik_em']:8.2f} {r['gap']:6.2f} {r['rmse_igmm']:9.3f} {r['rmse_em']:8.3f} "
                  f"{r['ratio']:6.2f} {r['fit_s']:6.2f}")


if __name__ == "__main__":
    main()
