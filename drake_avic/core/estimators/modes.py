"""Contact-mode recognition and identification with BIRCH (no Drake import).

Paper, Section "Contact Mode Recognition and Identification" and Algorithm 1
lines 4-7 (``detect_classify_mode``): when a transition is suspected, a short
batch of features is classified against a library of known modes kept by ONE
incremental BIRCH clustering (``sklearn.cluster.Birch``, ``partial_fit``).
"The fraction of the input feature vectors assigned to any cluster determines
the confidence in the corresponding mode"; above a threshold that mode is
used, otherwise a new mode is created.

Feature (``eq:mu_f_R``): mu_hat = ||F_t|| / R, independent of the applied normal
force R. Samples with R below ``min_normal_force_N`` are free space and map to
the sentinel ``FREE_SPACE_FEATURE`` (far from every friction), so free space is
a mode of its own and nothing is ever divided by ~0.

Design (choices not fixed by the paper):

* Mode ids are 0, 1, 2, ... in order of creation. Each mode keeps its OWN list
  of subcluster centroids (and approximate weights). Decisions use these lists,
  never BIRCH subcluster indices (BIRCH reorders ``subcluster_centers_`` when
  nodes split). After each ``partial_fit`` every BIRCH subcluster is given to
  the mode of the nearest previously known centroid within ``threshold``, or
  else to the mode of the batch just fitted; a mode that receives none keeps
  its previous centroids.
* Assignment: a sample belongs to the mode of its nearest centroid when it is
  within ``tolerance_factor * threshold`` (1.5 x by default: a subcluster's
  radius is <= threshold, and 1.5 x covers the tails of a surface whose feature
  noise is ~threshold/2); otherwise it is novel (unassigned).
* Only the samples attributed to the decided mode are fed to BIRCH (the inliers
  of an existing mode; the novel samples of a new mode): a few spikes in a
  batch of a known mode do not plant stray subclusters in it, and a new mode is
  not fed the samples that look like other modes.
* A new mode needs at least ``min_batch`` novel samples; a batch whose best
  share is below ``confidence_threshold`` but which has fewer novel samples is
  a mixture of known modes: it is reported ``ambiguous`` (best existing mode,
  library unchanged) and the caller should collect another batch. So is, under
  sensor noise (``decide(..., noisy=True)``), a batch whose best existing mode
  holds more of it than its novel samples do: those are that mode's noisy tails
  (multi_collision's touch-down on the table under 1 N, 61 % and 78 % the
  table's, founded modes 0.007 and 0.051 from it), not a surface of their own.
* BIRCH lets a heavy subcluster absorb far samples (its radius test is on the
  union): after many visits of S2 (mu ~ 0.514) a first batch of S3 (0.574)
  would be swallowed by S2's subcluster. Before every fit the tree is
  therefore rebuilt from representatives -- each centroid repeated
  min(weight, ``rebuild_cap``) times, interleaved across centroids -- so the
  existing subclusters are light. The tree is never kept: the library's
  learned state is its centroids, weights and per-mode statistics, one
  fixed-size array (``state_layout``), so it can live in a Drake Context and a
  ``to_dict`` round trip is exact.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.cluster import Birch

from drake_avic.core.estimators.learned_fields import FieldError, count, non_negative, numbers

FREE_SPACE_FEATURE = -1.0
"""Feature value of a free-space sample (no contact): far from every friction."""

_FORMAT = "drake_avic.ModeLibrary"


@dataclass
class LibraryParams:
    """ModeLibrary's thresholds and their defaults (`mode_detection.threshold`, `.confidence_threshold`)."""

    threshold: float = 0.02             # BIRCH subcluster radius on the friction feature
    confidence_threshold: float = 0.8   # share of a batch that makes it an existing mode


def friction_feature(tangential_force_N: np.ndarray | float, normal_force_N: np.ndarray | float,
                     min_normal_force_N: float = 1.0, *, axis: int | None = None) -> np.ndarray | float:
    """mu_hat = ||F_t|| / R (``eq:mu_f_R``), vectorised; free space -> FREE_SPACE_FEATURE.

    ``tangential_force_N`` holds magnitudes (``axis=None``; the absolute value is
    used) or vectors whose norm is taken over ``axis``; it broadcasts with
    ``normal_force_N``. A sample with R < ``min_normal_force_N`` (or R NaN) is
    free space. Returns a float for scalar input, else an ndarray.
    """
    if not min_normal_force_N > 0:
        raise ValueError(f"min_normal_force_N must be > 0, got {min_normal_force_N}")
    ft = np.asarray(tangential_force_N, dtype=float)
    ft = np.abs(ft) if axis is None else np.linalg.norm(ft, axis=axis)
    ft, r = np.broadcast_arrays(ft, np.asarray(normal_force_N, dtype=float))
    contact = r >= min_normal_force_N
    out = np.full(r.shape, FREE_SPACE_FEATURE)
    np.divide(ft, r, out=out, where=contact)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class ModeDecision:
    """Outcome of ``ModeLibrary.decide`` / ``peek`` for one batch."""
    mode: int                    # decided mode (a new id when ``new``)
    new: bool                    # a new mode was (would be) created
    transition: bool             # mode != current_mode (False: still the current mode)
    confidence: float            # share of the batch assigned to the best existing mode
    runner_up_confidence: float  # share assigned to the second-best existing mode
    shares: dict                 # existing mode -> share of the batch
    novel_share: float           # share assigned to no mode
    ambiguous: bool = False      # mixture of known modes: library not updated


@dataclass(frozen=True)
class ModeInfo:
    """Summary of one mode of the library."""
    mode: int
    centroids: tuple
    weights: tuple        # approximate samples per centroid
    sample_count: int     # samples fed to BIRCH for this mode
    visits: int           # batches decided as this mode (creation included)
    mean: float           # feature mean / std over those samples
    std: float


#: Most contact modes a library holds; AVIC keeps one forward model for each (core.laws.avic).
MAX_MODES = 16


@lru_cache(maxsize=None)
def state_layout(max_modes: int, max_subclusters: int) -> dict[str, tuple[slice, tuple[int, ...]]]:
    """The named parts of a library's state array: name -> (slice of the flat array, shape).

    ``mode_count`` (1); per mode (rows, in order of creation): ``centroid_count``,
    ``sample_count``, ``visits``, ``mean``, ``m2`` (Chan's sum of squares); per mode
    and subcluster: ``centroids`` and ``weights`` (the first ``centroid_count`` of a row).
    """
    M, S = int(max_modes), int(max_subclusters)
    shapes = {"mode_count": (1,), "centroid_count": (M,), "sample_count": (M,), "visits": (M,),
              "mean": (M,), "m2": (M,), "centroids": (M, S), "weights": (M, S)}
    out, start = {}, 0
    for name, shape in shapes.items():
        size = int(np.prod(shape))
        out[name] = (slice(start, start + size), shape)
        start += size
    return out


_PER_MODE = ("sample_count", "visits", "mean", "m2")


class ModeLibrary(BaseEstimator):
    """Library of contact modes over ONE incremental BIRCH tree (Algorithm 1, lines 4-7).

    The learned state is one flat array, ``state_`` (named parts: ``state_layout``),
    of a fixed size set by ``max_modes`` and ``max_subclusters``; BIRCH is rebuilt
    from it for every batch it learns from and never kept.

    Parameters
    ----------
    threshold : BIRCH subcluster radius, feature units (0.02 separates 0.514 from 0.574).
    confidence_threshold : share of a batch needed to call it an existing mode.
    branching_factor : BIRCH branching factor.
    min_batch : smallest batch accepted, and fewest novel samples founding a mode.
    tolerance_factor : a sample is assigned within tolerance_factor * threshold of a centroid.
    rebuild_cap : most representatives per centroid when the tree is rebuilt for a new mode.
    known_rebuild_cap : the same for a batch of a known mode (near its full weight; bounds the cost).
    max_modes : most modes the library holds (a ValueError names it when a new one does not fit).
    max_subclusters : most centroids per mode (likewise).
    """

    def __init__(self, threshold=LibraryParams.threshold, confidence_threshold=LibraryParams.confidence_threshold,
                 branching_factor=50, min_batch=20, tolerance_factor=1.5, rebuild_cap=50, known_rebuild_cap=1000,
                 max_modes=MAX_MODES, max_subclusters=32):
        self.threshold = threshold
        self.confidence_threshold = confidence_threshold
        self.branching_factor = branching_factor
        self.min_batch = min_batch
        self.tolerance_factor = tolerance_factor
        self.rebuild_cap = rebuild_cap
        self.known_rebuild_cap = known_rebuild_cap
        self.max_modes = max_modes
        self.max_subclusters = max_subclusters

    # ------------------------------------------------------------------ state
    @property
    def state_size(self) -> int:
        return sum(sl.stop - sl.start for sl, _ in state_layout(self.max_modes, self.max_subclusters).values())

    def empty_state(self) -> np.ndarray:
        """The state array of a library that knows no mode."""
        return np.zeros(self.state_size)

    def set_state(self, state: np.ndarray, copy: bool = True) -> "ModeLibrary":
        """Adopt a state array (``copy=False``: work in it, e.g. a Context's state); returns self."""
        self._check_params()
        state = np.asarray(state, dtype=float)
        if state.shape != (self.state_size,):
            raise ValueError(f"a mode library state of max_modes={self.max_modes}, max_subclusters="
                             f"{self.max_subclusters} has {self.state_size} values, got shape {state.shape}")
        self.state_ = state.copy() if copy else state
        return self

    def _part(self, name: str) -> np.ndarray:
        sl, shape = state_layout(self.max_modes, self.max_subclusters)[name]
        return self._state()[sl].reshape(shape)

    @property
    def centroids_(self) -> np.ndarray:
        """(max_modes, max_subclusters) view: each mode's subcluster centroids."""
        return self._part("centroids")

    @property
    def weights_(self) -> np.ndarray:
        """(max_modes, max_subclusters) view: approximate samples per centroid."""
        return self._part("weights")

    @property
    def mode_count(self) -> int:
        return int(self._state()[0]) if hasattr(self, "state_") else 0

    @property
    def modes(self) -> list[ModeInfo]:
        out = []
        for m in range(self.mode_count):
            k = int(self._part("centroid_count")[m])
            count, visits, mean, m2 = (float(self._part(name)[m]) for name in _PER_MODE)
            out.append(ModeInfo(m, tuple(float(c) for c in self.centroids_[m, :k]),
                                tuple(float(w) for w in self.weights_[m, :k]), int(count), int(visits),
                                mean, float(np.sqrt(m2 / count)) if count else 0.0))
        return out

    # ------------------------------------------------------------------ public
    def peek(self, batch) -> dict:
        """The shares (existing mode -> share of the batch) ``decide`` would see; no update."""
        return self._judge(self._validate(batch), None)[0].shares

    def decide(self, batch, current_mode=None, noisy: bool = False) -> ModeDecision:
        """Classify a batch of features as an existing or a new mode and update the library.

        Existing mode when its share >= confidence_threshold (its inliers are
        fed to BIRCH); otherwise a new mode from the novel samples (at least
        ``min_batch`` of them, and under sensor noise (`noisy`) more than the best existing
        mode's; else ``ambiguous``, nothing updated).
        Raises ValueError for a batch smaller than ``min_batch`` or not finite,
        and when a new mode or centroid does not fit ``max_modes`` / ``max_subclusters``.
        """
        x = self._validate(batch)
        decision, labels = self._judge(x, current_mode, noisy)
        if decision.ambiguous:
            return decision
        if decision.new:
            if decision.mode >= self.max_modes:
                raise ValueError(f"mode library full: a new mode would be mode {decision.mode + 1} "
                                 f"of max_modes={self.max_modes}")
            fed = x[labels == -1]
            self.state_[0] += 1                # the new row is all zeros
        else:
            fed = x[labels == decision.mode]
        self._fit(fed, decision.mode, decision.new)
        self._add_stats(decision.mode, fed)
        return decision

    def to_dict(self) -> dict:
        """JSON-able named dump of the state (the first ``mode_count`` rows) and the parameters."""
        n = self.mode_count
        named = {name: self._part(name)[:n].tolist() for name in state_layout(1, 1) if name != "mode_count"}
        return dict(format=_FORMAT, version=2, params=self.get_params(), mode_count=n, **named)

    def state_from_dict(self, data: dict) -> np.ndarray:
        """The state array, in this library's layout, of a ``to_dict`` dump (version 2, or 1 of
        earlier releases: the same numbers as a list of per-mode records)."""
        version = data.get("version")
        if data.get("format") != _FORMAT or type(version) is not int or version not in (1, 2):
            raise ValueError(f"mode_library: format {data.get('format')!r} version {version!r} "
                             f"is not a {_FORMAT} of version 1 or 2")
        if version == 1:
            modes = data["modes"]
            if not isinstance(modes, list) or not all(isinstance(r, dict) for r in modes):
                raise FieldError("modes", "is not a list of objects")
            rows = {name: [numbers(r[name], f"modes[{m}].{name}") for m, r in enumerate(modes)]
                    for name in ("centroids", "weights") + _PER_MODE}
            rows["centroid_count"] = [float(len(c)) for c in rows["centroids"]]
            n = len(modes)
        else:
            n = count(data["mode_count"], "mode_count")
        if n > self.max_modes:
            raise FieldError("mode_count", f"{n} is above the cap {self.max_modes} "
                                           f"({n} modes do not fit max_modes={self.max_modes})")
        if version == 2:
            rows = {name: numbers(data[name], name) for name in state_layout(1, 1) if name != "mode_count"}
            for name, row in rows.items():
                if row.ndim != (2 if name in ("centroids", "weights") else 1) or len(row) < n:
                    raise FieldError(name, f"has shape {row.shape}, not {n} rows (mode_count)")
        lib = type(self)(**self.get_params()).set_state(self.empty_state())
        lib.state_[0] = n
        for m in range(n):
            k = count(rows["centroid_count"][m], f"centroid_count[{m}]", cap=self.max_subclusters)
            for name in ("centroids", "weights"):
                if len(rows[name][m]) < k:
                    raise FieldError(f"{name}[{m}]", f"has {len(rows[name][m])} values for {k} centroids")
            non_negative(rows["weights"][m][:k], f"weights[{m}]")
            for name in ("sample_count", "visits"):
                count(float(rows[name][m]), f"{name}[{m}]")
            non_negative(rows["m2"][m], f"m2[{m}]")
            lib.centroids_[m, :k] = rows["centroids"][m][:k]
            lib.weights_[m, :k] = rows["weights"][m][:k]
            for name in ("centroid_count",) + _PER_MODE:
                lib._part(name)[m] = rows[name][m]
        return lib.state_

    @classmethod
    def from_dict(cls, data: dict) -> "ModeLibrary":
        """Inverse of ``to_dict`` (reads version 1 too), with the dump's parameters."""
        lib = cls(**data.get("params", {}))
        return lib.set_state(lib.state_from_dict(data), copy=False)

    # ---------------------------------------------------------------- internal
    def _state(self) -> np.ndarray:
        if not hasattr(self, "state_"):
            self.set_state(self.empty_state(), copy=False)
        return self.state_

    def _check_params(self):
        if not self.threshold > 0:
            raise ValueError("threshold must be > 0")
        if not 0 < self.confidence_threshold <= 1:
            raise ValueError("confidence_threshold must be in (0, 1]")
        if (int(self.min_batch) < 1 or int(self.rebuild_cap) < 1 or int(self.known_rebuild_cap) < 1 or not self.tolerance_factor > 0
                or int(self.max_modes) < 1 or int(self.max_subclusters) < 1):
            raise ValueError("min_batch, rebuild_cap, tolerance_factor, max_modes and max_subclusters "
                             "must be positive")

    def _new_birch(self) -> Birch:
        return Birch(threshold=self.threshold, branching_factor=self.branching_factor,
                     n_clusters=None)

    def _validate(self, batch) -> np.ndarray:
        self._state()
        x = np.asarray(batch, dtype=float)
        if x.ndim == 2 and x.shape[1] == 1:
            x = x[:, 0]
        if x.ndim != 1:
            raise ValueError(f"batch must have shape (n,) or (n, 1), got {x.shape}")
        if x.size < self.min_batch:
            raise ValueError(f"batch of {x.size} samples < min_batch={self.min_batch}")
        if not np.isfinite(x).all():
            raise ValueError("batch contains non-finite features")
        return x

    def _table(self):
        """All centroids, their modes and weights, as flat arrays (mode by mode)."""
        n = self.mode_count
        held = np.arange(self.max_subclusters)[None, :] < self._part("centroid_count")[:n, None]
        owner = np.broadcast_to(np.arange(n)[:, None], held.shape)
        return self.centroids_[:n][held], owner[held], self.weights_[:n][held]

    def _labels(self, x: np.ndarray) -> np.ndarray:
        """Mode of the nearest centroid within tolerance, -1 when novel."""
        cent, owner, _ = self._table()
        if cent.size == 0:
            return np.full(x.size, -1)
        d = np.abs(x[:, None] - cent[None, :])
        j = d.argmin(axis=1)
        ok = d[np.arange(x.size), j] <= self.tolerance_factor * self.threshold
        return np.where(ok, owner[j], -1)

    def _judge(self, x, current_mode, noisy=False):
        labels = self._labels(x)
        n = x.size
        shares = {m: float(np.count_nonzero(labels == m)) / n for m in range(self.mode_count)}
        ranked = sorted(shares.items(), key=lambda kv: (-kv[1], kv[0]))
        best, conf = ranked[0] if ranked else (None, 0.0)
        runner = ranked[1][1] if len(ranked) > 1 else 0.0
        n_novel = int(np.count_nonzero(labels == -1))
        ambiguous = False
        if best is not None and conf >= self.confidence_threshold:
            mode, new = best, False
        elif n_novel >= self.min_batch and not (noisy and n_novel < conf * n):
            mode, new = self.mode_count, True
        else:
            mode, new, ambiguous = best, False, True
        decision = ModeDecision(mode=int(mode), new=new, transition=mode != current_mode,
                                confidence=conf, runner_up_confidence=runner, shares=shares,
                                novel_share=n_novel / n, ambiguous=ambiguous)
        return decision, labels

    def _rebuilt_birch(self, cap: int) -> Birch:
        """A fresh tree from each centroid repeated min(weight, cap) times, interleaved."""
        birch = self._new_birch()
        cent, _, w = self._table()
        if cent.size:
            reps = np.clip(np.rint(w), 1, int(cap)).astype(int)
            rounds = [cent[reps > k] for k in range(reps.max())]
            birch.partial_fit(np.concatenate(rounds)[:, None])
        return birch

    def _fit(self, fed: np.ndarray, mode: int, new: bool):
        """partial_fit the fed samples on the tree rebuilt from the library, then re-map BIRCH
        subclusters to modes. Before a new mode the centroids' weights are capped at
        `rebuild_cap` (a heavy subcluster would swallow the new batch); a known mode's batch
        meets the centroids near their full weight (`known_rebuild_cap`), as in a tree kept from
        tick to tick: at `rebuild_cap`, H2's returning S2 batch at 5 N pulled S2 towards S3."""
        prev_c, prev_o, prev_w = self._table()
        birch = self._rebuilt_birch(self.rebuild_cap if new else self.known_rebuild_cap)
        if fed.size:
            birch.partial_fit(fed[:, None])
        if not hasattr(birch, "subcluster_centers_"):
            return
        centers = birch.subcluster_centers_[:, 0]
        owner = np.full(centers.size, mode)
        if prev_c.size:
            d = np.abs(centers[:, None] - prev_c[None, :])
            j = d.argmin(axis=1)
            near = d[np.arange(centers.size), j] <= self.threshold
            owner[near] = prev_o[j[near]]
        nearest_fed = (np.abs(fed[:, None] - centers[None, :]).argmin(axis=1)
                       if fed.size else np.zeros(0, int))
        counts = self._part("centroid_count")
        for m in range(self.mode_count):
            mine = np.flatnonzero(owner == m)
            if mine.size == 0:                 # keep the previous centroids (or found them)
                if counts[m] == 0 and m == mode and fed.size:
                    self._set_centroids(m, [float(fed.mean())], [float(fed.size)])
                continue
            weights = np.array([np.count_nonzero(nearest_fed == k) for k in mine], float)
            for c, w in zip(prev_c[prev_o == m], prev_w[prev_o == m]):
                weights[np.abs(centers[mine] - c).argmin()] += w
            self._set_centroids(m, centers[mine], weights)

    def _set_centroids(self, m: int, centroids, weights):
        centroids, weights = _merged(np.asarray(centroids, float), np.asarray(weights, float), self.max_subclusters)
        k = len(centroids)
        self.centroids_[m, :] = 0.0
        self.weights_[m, :] = 0.0
        self.centroids_[m, :k] = centroids
        self.weights_[m, :k] = weights
        self._part("centroid_count")[m] = k

    def _add_stats(self, m: int, fed: np.ndarray):
        """Visit count and Chan's parallel update of count / mean / M2."""
        count, visits, mean, m2 = (self._part(name)[m:m + 1] for name in _PER_MODE)
        visits += 1
        if fed.size == 0:
            return
        n_a, n_b = float(count[0]), fed.size
        mean_b, m2_b = float(fed.mean()), float(((fed - fed.mean()) ** 2).sum())
        delta = mean_b - float(mean[0])
        n = n_a + n_b
        mean += delta * n_b / n
        m2 += m2_b + delta * delta * n_a * n_b / n
        count[0] = n


def _merged(centroids: np.ndarray, weights: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
    """At most `cap` centroids: the two closest merged (weighted mean, summed weight) until they
    fit, as BIRCH merges subclusters when its tree is full; a mode's summary stays in its slots."""
    order = np.argsort(centroids, kind="stable")
    c, w = list(centroids[order]), list(weights[order])
    while len(c) > cap:
        i = int(np.argmin(np.diff(c)))
        total = w[i] + w[i + 1]
        c[i] = (c[i] * w[i] + c[i + 1] * w[i + 1]) / total if total > 0 else 0.5 * (c[i] + c[i + 1])
        w[i] = total
        del c[i + 1], w[i + 1]
    if len(c) == len(centroids):
        return centroids, weights                      # fits: as given (the order is BIRCH's)
    return np.array(c), np.array(w)
