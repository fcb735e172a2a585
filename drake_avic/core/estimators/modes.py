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
  library unchanged) and the caller should collect another batch.
* BIRCH lets a heavy subcluster absorb far samples (its radius test is on the
  union): after many visits of S2 (mu ~ 0.514) a first batch of S3 (0.574)
  would be swallowed by S2's subcluster. Before fitting a new mode the tree is
  therefore rebuilt from representatives -- each centroid repeated
  min(weight, ``rebuild_cap``) times, interleaved across centroids -- so the
  existing subclusters are light. ``from_dict`` uses the same rebuild
  (approximation: exact centroid lists, capped weights; decisions right after a
  round trip are identical, later updates move centroids slightly differently).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.cluster import Birch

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


class ModeLibrary(BaseEstimator):
    """Library of contact modes over ONE incremental BIRCH tree (Algorithm 1, lines 4-7).

    Parameters
    ----------
    threshold : BIRCH subcluster radius, feature units (0.02 separates 0.514 from 0.574).
    confidence_threshold : share of a batch needed to call it an existing mode.
    branching_factor : BIRCH branching factor.
    min_batch : smallest batch accepted, and fewest novel samples founding a mode.
    tolerance_factor : a sample is assigned within tolerance_factor * threshold of a centroid.
    rebuild_cap : most representatives per centroid when the tree is rebuilt.
    """

    def __init__(self, threshold=LibraryParams.threshold, confidence_threshold=LibraryParams.confidence_threshold,
                 branching_factor=50, min_batch=20, tolerance_factor=1.5, rebuild_cap=50):
        self.threshold = threshold
        self.confidence_threshold = confidence_threshold
        self.branching_factor = branching_factor
        self.min_batch = min_batch
        self.tolerance_factor = tolerance_factor
        self.rebuild_cap = rebuild_cap

    # ------------------------------------------------------------------ public
    @property
    def mode_count(self) -> int:
        return len(getattr(self, "modes_", ()))

    @property
    def modes(self) -> list[ModeInfo]:
        return [ModeInfo(m, tuple(r["centroids"]), tuple(r["weights"]), r["count"], r["visits"],
                         r["mean"], float(np.sqrt(r["m2"] / r["count"])) if r["count"] else 0.0)
                for m, r in enumerate(getattr(self, "modes_", ()))]

    def peek(self, batch) -> dict:
        """The shares (existing mode -> share of the batch) ``decide`` would see; no update."""
        self._ensure_state()
        return self._judge(self._validate(batch), None)[0].shares

    def decide(self, batch, current_mode=None) -> ModeDecision:
        """Classify a batch of features as an existing or a new mode and update the library.

        Existing mode when its share >= confidence_threshold (its inliers are
        fed to BIRCH); otherwise a new mode from the novel samples (at least
        ``min_batch`` of them; else ``ambiguous``, nothing updated).
        Raises ValueError for a batch smaller than ``min_batch`` or not finite.
        """
        self._ensure_state()
        x = self._validate(batch)
        decision, labels = self._judge(x, current_mode)
        if decision.ambiguous:
            return decision
        if decision.new:
            fed = x[labels == -1]
            self.modes_.append(dict(centroids=[], weights=[], count=0, visits=0, mean=0.0, m2=0.0))
            self._rebuild()
        else:
            fed = x[labels == decision.mode]
        self._fit(fed, decision.mode)
        self._add_stats(self.modes_[decision.mode], fed)
        return decision

    def to_dict(self) -> dict:
        """JSON-able state (lists, ints, floats): parameters and per-mode records."""
        modes = [dict(centroids=[float(c) for c in r["centroids"]],
                      weights=[float(w) for w in r["weights"]], sample_count=int(r["count"]),
                      visits=int(r["visits"]), mean=float(r["mean"]), m2=float(r["m2"]))
                 for r in getattr(self, "modes_", ())]
        return dict(format=_FORMAT, version=1, params=self.get_params(), modes=modes)

    @classmethod
    def from_dict(cls, data: dict) -> "ModeLibrary":
        """Inverse of ``to_dict``; BIRCH is rebuilt from capped representatives."""
        if data.get("format") != _FORMAT or data.get("version") != 1:
            raise ValueError("not a ModeLibrary v1 dict")
        lib = cls(**data["params"])
        lib._ensure_state()
        lib.modes_ = [dict(centroids=[float(c) for c in r["centroids"]],
                           weights=[float(w) for w in r["weights"]], count=int(r["sample_count"]),
                           visits=int(r["visits"]), mean=float(r["mean"]), m2=float(r["m2"]))
                      for r in data["modes"]]
        lib._rebuild()
        return lib

    # ---------------------------------------------------------------- internal
    def _ensure_state(self):
        if hasattr(self, "modes_"):
            return
        if not self.threshold > 0:
            raise ValueError("threshold must be > 0")
        if not 0 < self.confidence_threshold <= 1:
            raise ValueError("confidence_threshold must be in (0, 1]")
        if int(self.min_batch) < 1 or int(self.rebuild_cap) < 1 or not self.tolerance_factor > 0:
            raise ValueError("min_batch, rebuild_cap and tolerance_factor must be positive")
        self.modes_ = []
        self.birch_ = self._new_birch()

    def _new_birch(self) -> Birch:
        return Birch(threshold=self.threshold, branching_factor=self.branching_factor,
                     n_clusters=None)

    def _validate(self, batch) -> np.ndarray:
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
        """All centroids, their modes and weights, as flat arrays."""
        c = [v for r in self.modes_ for v in r["centroids"]]
        o = [m for m, r in enumerate(self.modes_) for _ in r["centroids"]]
        w = [v for r in self.modes_ for v in r["weights"]]
        return np.array(c, float), np.array(o, int), np.array(w, float)

    def _labels(self, x: np.ndarray) -> np.ndarray:
        """Mode of the nearest centroid within tolerance, -1 when novel."""
        cent, owner, _ = self._table()
        if cent.size == 0:
            return np.full(x.size, -1)
        d = np.abs(x[:, None] - cent[None, :])
        j = d.argmin(axis=1)
        ok = d[np.arange(x.size), j] <= self.tolerance_factor * self.threshold
        return np.where(ok, owner[j], -1)

    def _judge(self, x, current_mode):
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
        elif n_novel >= self.min_batch:
            mode, new = self.mode_count, True
        else:
            mode, new, ambiguous = best, False, True
        decision = ModeDecision(mode=int(mode), new=new, transition=mode != current_mode,
                                confidence=conf, runner_up_confidence=runner, shares=shares,
                                novel_share=n_novel / n, ambiguous=ambiguous)
        return decision, labels

    def _rebuild(self):
        """Fresh tree from each centroid repeated min(weight, rebuild_cap) times, interleaved."""
        self.birch_ = self._new_birch()
        cent, _, w = self._table()
        if cent.size == 0:
            return
        reps = np.clip(np.rint(w), 1, int(self.rebuild_cap)).astype(int)
        rounds = [cent[reps > k] for k in range(reps.max())]
        self.birch_.partial_fit(np.concatenate(rounds)[:, None])

    def _fit(self, fed: np.ndarray, mode: int):
        """partial_fit the fed samples, then re-map BIRCH subclusters to modes."""
        prev_c, prev_o, prev_w = self._table()
        if fed.size:
            self.birch_.partial_fit(fed[:, None])
        if not hasattr(self.birch_, "subcluster_centers_"):
            return
        centers = self.birch_.subcluster_centers_[:, 0]
        owner = np.full(centers.size, mode)
        if prev_c.size:
            d = np.abs(centers[:, None] - prev_c[None, :])
            j = d.argmin(axis=1)
            near = d[np.arange(centers.size), j] <= self.threshold
            owner[near] = prev_o[j[near]]
        nearest_fed = (np.abs(fed[:, None] - centers[None, :]).argmin(axis=1)
                       if fed.size else np.zeros(0, int))
        for m, rec in enumerate(self.modes_):
            mine = np.flatnonzero(owner == m)
            if mine.size == 0:                 # keep the previous centroids (or found them)
                if not rec["centroids"] and m == mode and fed.size:
                    rec["centroids"], rec["weights"] = [float(fed.mean())], [float(fed.size)]
                continue
            weights = np.array([np.count_nonzero(nearest_fed == k) for k in mine], float)
            for c, w in zip(prev_c[prev_o == m], prev_w[prev_o == m]):
                weights[np.abs(centers[mine] - c).argmin()] += w
            rec["centroids"] = [float(c) for c in centers[mine]]
            rec["weights"] = [float(w) for w in weights]

    @staticmethod
    def _add_stats(rec: dict, fed: np.ndarray):
        """Visit count and Chan's parallel update of count / mean / M2."""
        rec["visits"] += 1
        if fed.size == 0:
            return
        n_a, n_b = rec["count"], fed.size
        mean_b, m2_b = float(fed.mean()), float(((fed - fed.mean()) ** 2).sum())
        delta = mean_b - rec["mean"]
        n = n_a + n_b
        rec["mean"] += delta * n_b / n
        rec["m2"] += m2_b + delta * delta * n_a * n_b / n
        rec["count"] = n
