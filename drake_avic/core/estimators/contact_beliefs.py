"""Contact anticipation: Gaussian beliefs over contact positions (no Drake import).

Paper, Section "Predicting contact changes" (`sec:probform-kf-pred`). Each
expected contact location c (task space, m) is a multivariate Gaussian whose
covariance ellipsoid is the "region of anticipated mode transition" C. It is
refined over trials with a Kalman filter on the state equation

    c_dot = A c + B u + w,

read per trial (discrete time, k = trial index) as c_{k+1} = A c_k + B u_k + w_k
with A = I (static, "positively activated" objects), B = 0 (the robot does not
move them) and w ~ N(0, Q), Q = process_std^2 I (small). The sensor model is
the end-effector position from forward kinematics when the contact is felt:
z = H c + v, H = I, v ~ N(0, R), R = J Sigma_q J^T from the joint-encoder noise
(`measurement_covariance_from_joint_noise`) or a given diagonal.

Trial protocol (`ContactBeliefs`):

* `start_trial()`  -> every belief `predict()`s once (one trial of process noise);
* `record_contact(p, kind)` when a contact change is felt at p -> the belief
  that explains it (`associate`, Mahalanobis gate) is `update()`d; failing that,
  a belief of the same kind and segment within `moved_gate_m` of p (Euclidean)
  is that contact, moved (`associate_moved`): it is `relocate()`d, its
  covariance grown by the squared displacement before the update, so that the
  estimate follows the measurement at once; failing that, a belief of an
  earlier segment not felt in this trial is, by the same two tests
  (`associate_passed`: its segment ended without meeting it, a later one did);
  otherwise a new belief is `discover()`ed for the next trials;
* `end_of_trial()` -> every belief whose contact was *not* felt is widened,
  P <- factor P ("a belief whose contact is not felt is widened, not silently
  kept"): the true contact lies outside the anticipated region or the plan
  no longer reaches it, so the region must grow.

Regions are n-sigma ellipsoids {x : (x - c)^T P^-1 (x - c) <= n^2}.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Mapping, Optional, Sequence, Union

import numpy as np
from filterpy.kalman import KalmanFilter
from numba import njit

from drake_avic.core.motion.transition_schedule import REGION_N_STD
from drake_avic.core.layout import Layout

try:        # the gufunc behind np.linalg.solve(a, b) for a vector b (private: used with a fallback)
    from numpy.linalg._umath_linalg import solve1 as _solve1
except ImportError:                                     # pragma: no cover
    _solve1 = None

__all__ = [
    "CONTACT_KINDS",
    "Ellipsoid",
    "ContactBelief",
    "ContactBeliefs",
    "measurement_covariance_from_joint_noise",
    "entry_distance",
    "belief_layout",
    "belief_name",
    "first_ahead",
    "MAX_CONTACTS",
]

#: Kinds of contact change (paper, Section `sec:probform-kf-pred`): collisions
#: (impact transitions) and impact-less transitions (`expected_contacts[].kind`).
CONTACT_KINDS: tuple[str, ...] = ("collision", "impactless")

ArrayLike = Union[Sequence[float], np.ndarray]

DEFAULT_PROCESS_STD = 0.0005  # m per trial
DEFAULT_MEASUREMENT_STD = 1e-3  # m, isotropic, when no R is given
DEFAULT_WIDEN_FACTOR = 4.0  # P <- 4 P, i.e. std x 2
DEFAULT_GATE_N_STD = 3.0
DEFAULT_DISCOVERY_STD = 0.01  # m
#: A contact felt this close (m) to a belief of its kind that the Mahalanobis gate refuses is
#: that contact, moved (an obstacle shifted by a few cm), not a new one.
DEFAULT_MOVED_GATE_M = 0.05
#: Contacts (expected and discovered) the fixed-size belief array holds.
MAX_CONTACTS = 8


def measurement_covariance_from_joint_noise(J: ArrayLike, sigma_q: Union[float, ArrayLike]) -> np.ndarray:
    """R = J Sigma_q J^T: end-effector position noise from joint-encoder noise.

    `J` is the 3 x n positional Jacobian (m/rad) at the contact configuration,
    `sigma_q` the per-joint encoder std (rad, scalar or length n). First-order
    propagation through forward kinematics (sensor model of `sec:probform-kf-pred`).
    """
    J = np.atleast_2d(np.asarray(J, dtype=float))
    if J.shape[0] != 3:
        raise ValueError(f"J must be 3 x n (positional Jacobian), got shape {J.shape}")
    sigma = np.broadcast_to(np.asarray(sigma_q, dtype=float), (J.shape[1],))
    if np.any(sigma < 0) or not np.all(np.isfinite(sigma)):
        raise ValueError("sigma_q must be finite and non-negative")
    R = (J * sigma**2) @ J.T
    return 0.5 * (R + R.T)


def _as_R(R: Any) -> np.ndarray:
    """3 x 3 measurement covariance from None (1 mm isotropic), a diagonal (3,) of variances, or a 3 x 3."""
    if R is None:
        return DEFAULT_MEASUREMENT_STD**2 * np.eye(3)
    R = np.asarray(R, dtype=float)
    if R.shape == (3,):
        R = np.diag(R)
    if R.shape != (3, 3):
        raise ValueError(f"R must be a 3-vector of variances or a 3 x 3 matrix, got shape {R.shape}")
    R = 0.5 * (R + R.T)
    if np.linalg.eigvalsh(R).min() < 0 or not np.all(np.isfinite(R)):
        raise ValueError("R must be a finite positive semi-definite covariance")
    return R


def _in_segment(b: ContactBelief, segment: Optional[int]) -> bool:
    """Whether b may explain a contact felt in plan segment `segment` (either unknown: yes)."""
    return segment is None or b.segment is None or b.segment == segment


def _vec3(p: ArrayLike, what: str) -> np.ndarray:
    v = np.asarray(p, dtype=float).reshape(-1)
    if v.shape != (3,) or not all(map(math.isfinite, v.tolist())):     # (np.isfinite costs µs per tick)
        raise ValueError(f"{what} must be 3 finite numbers, got {p!r}")
    return v


def _solve_each(P: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P^-1 b for stacks of 3 x 3 matrices P (..., 3, 3) and vectors b (..., 3), broadcast: one LAPACK
    solve per vector, so each is bit-for-bit `np.linalg.solve(P_i, b_i)` (a solve with several vectors
    as the columns of one right-hand side rounds differently)."""
    if _solve1 is None:
        return np.linalg.solve(P, b[..., None])[..., 0]
    x = _solve1(P, b, signature="dd->d")   # np.linalg.solve's own gufunc, without its ~10 µs of checks
    if not math.isfinite(x.sum()):         # a singular P gives NaN (and a RuntimeWarning): let
        return np.linalg.solve(P, b[..., None])[..., 0]     # np.linalg.solve raise its LinAlgError
    return x


@njit(cache=True)
def _entry_root(g: float, a: float, b: float) -> float:
    """The entry root s >= 0 of a s^2 + 2 b s + g = 0 (`entry_distance`); 0 when g <= 0 (inside);
    NaN when the ray misses the region or it is behind (no NaN otherwise)."""
    if g <= 0.0:
        return 0.0
    disc = b * b - a * g
    if a <= 0.0 or disc < 0.0:
        return math.nan
    s = (-b - math.sqrt(disc)) / a  # the entry root (the smaller one)
    return s if s >= 0.0 else math.nan  # both roots < 0: the region is behind


def _get(obj: Any, key: str, default: Any = None) -> Any:
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


def entry_distance(mean: np.ndarray, P: np.ndarray, p: ArrayLike, direction: ArrayLike,
                   n_std: float = 1.0) -> Optional[float]:
    """Smallest s >= 0 (m) with p + s d/|d| in the n_std region of N(mean, P), or None if the ray
    misses it. 0 when p is already inside. Solves (e + s d)^T P^-1 (e + s d) = n_std^2."""
    d = _vec3(direction, "direction")
    nd = float(np.linalg.norm(d))
    if nd == 0.0:
        raise ValueError("direction must be non-zero")
    d = d / nd
    e = _vec3(p, "p") - mean
    Me = np.linalg.solve(P, e)
    Md = np.linalg.solve(P, d)
    s = _entry_root(float(e @ Me) - n_std**2, float(d @ Md), float(d @ Me))
    return None if math.isnan(s) else s


@dataclass(frozen=True)
class Ellipsoid:
    """An n-sigma covariance ellipsoid: center + sum_i t_i radii_i axes[:, i], |t| <= 1.

    `axes` columns are the unit principal axes (eigenvectors of P), `radii`
    the semi-axis lengths n_std sqrt(eig(P)) in m, ascending.
    """

    center: np.ndarray
    axes: np.ndarray
    radii: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """Shape matrix E with the ellipsoid = {x : (x - c)^T E^-1 (x - c) <= 1}."""
        return (self.axes * self.radii**2) @ self.axes.T


class ContactBelief:
    """Gaussian belief over one contact position, refined by a Kalman filter (`sec:probform-kf-pred`).

    Parameters
    ----------
    name, kind : identifier and "collision" | "impactless".
    position : initial guess of the contact position (m) -- the scenario's.
    std : initial per-axis std (m); P0 = diag(std^2).
    process_std : std (m) of the per-trial process noise w, Q = process_std^2 I.
    R : default measurement covariance: None (1 mm isotropic), a (3,) diagonal
        of variances (m^2) or a 3 x 3 matrix, e.g.
        `measurement_covariance_from_joint_noise(J, sigma_q)`.
    widen_factor : default factor (> 1) of `widen`, P <- factor P.
    segment : index of the plan segment in which the contact is met (None: unknown,
        the plan segment passing closest is assumed).

    Learned attributes: `filter_` (filterpy KalmanFilter, dim_x = dim_z = 3),
    `n_updates_` (measurements absorbed), `n_widened_` (trials not felt).
    """

    def __init__(
        self,
        name: str,
        kind: str,
        position: ArrayLike,
        std: Union[float, ArrayLike],
        *,
        process_std: float = DEFAULT_PROCESS_STD,
        R: Any = None,
        widen_factor: float = DEFAULT_WIDEN_FACTOR,
        segment: Optional[int] = None,
    ) -> None:
        if kind not in CONTACT_KINDS:
            raise ValueError(f"kind must be one of {CONTACT_KINDS}, got {kind!r}")
        if not name:
            raise ValueError("a contact belief needs a non-empty name")
        if not (process_std >= 0 and math.isfinite(process_std)):
            raise ValueError(f"process_std must be finite and >= 0, got {process_std}")
        if not widen_factor > 1:
            raise ValueError(f"widen_factor must be > 1, got {widen_factor}")
        std = np.broadcast_to(np.asarray(std, dtype=float), (3,)).copy()
        if np.any(std <= 0) or not np.all(np.isfinite(std)):
            raise ValueError(f"std must be 3 finite positive numbers, got {std!r}")
        self.name = str(name)
        self.kind = kind
        self.position = _vec3(position, "position")
        self.std0 = std
        self.process_std = float(process_std)
        self.R = _as_R(R)
        self.widen_factor = float(widen_factor)
        self.segment = None if segment is None else int(segment)

        kf = KalmanFilter(dim_x=3, dim_z=3)
        kf.x = self.position.reshape(3, 1).copy()
        kf.P = np.diag(std**2)
        kf.F = np.eye(3)  # A = I: static objects
        kf.B = np.zeros((3, 3))  # B = 0: the robot does not move them
        kf.H = np.eye(3)
        kf.Q = self.process_std**2 * np.eye(3)
        kf.R = self.R.copy()
        self.filter_ = kf
        self.n_updates_ = 0
        self.n_widened_ = 0

    # ------------------------------------------------------------------ filter
    def predict(self) -> "ContactBelief":
        """One trial of c_{k+1} = A c_k + B u_k + w_k (A = I, B = 0): P <- P + Q."""
        self.filter_.predict(u=np.zeros((3, 1)))
        return self

    def update(self, measured_position: ArrayLike, R: Any = None) -> "ContactBelief":
        """Kalman measurement update with the end-effector position where the contact was felt.

        `R` overrides the default measurement covariance for this measurement
        (e.g. J Sigma_q J^T at this configuration).
        """
        z = _vec3(measured_position, "measured_position").reshape(3, 1)
        self.filter_.update(z, R=self.R if R is None else _as_R(R))
        P = self.filter_.P
        self.filter_.P = 0.5 * (P + P.T)
        self.n_updates_ += 1
        return self

    def relocate(self, measured_position: ArrayLike, R: Any = None) -> "ContactBelief":
        """The contact moved: P <- P + diag(e^2), e the innovation, then `update`: the estimate
        goes almost all the way to the measurement, its covariance to about the measurement's."""
        e = _vec3(measured_position, "measured_position") - self.mean
        self.filter_.P = self.filter_.P + np.diag(e * e)
        return self.update(measured_position, R)

    def widen(self, factor: Optional[float] = None) -> "ContactBelief":
        """P <- factor P (factor > 1, default `widen_factor` = 4, i.e. std x 2) for a contact not felt."""
        factor = self.widen_factor if factor is None else float(factor)
        if not factor > 1:
            raise ValueError(f"widen factor must be > 1, got {factor}")
        self.filter_.P = factor * self.filter_.P
        self.n_widened_ += 1
        return self

    # ------------------------------------------------------------- accessors
    @property
    def mean(self) -> np.ndarray:
        """Current estimate of the contact position (m), shape (3,)."""
        return self.filter_.x.reshape(3).copy()

    @property
    def covariance(self) -> np.ndarray:
        """Current covariance P (m^2), 3 x 3."""
        return np.array(self.filter_.P, dtype=float)

    @property
    def std(self) -> np.ndarray:
        """sqrt(diag P) (m), shape (3,) -- the +- term of `tab:contact_preds`."""
        return np.sqrt(np.diag(self.filter_.P))

    # --------------------------------------------------------------- geometry
    def mahalanobis(self, p: ArrayLike, extra_covariance: Optional[np.ndarray] = None) -> float:
        """sqrt((p - c)^T (P + extra)^-1 (p - c))."""
        e = _vec3(p, "p") - self.mean
        S = self.covariance if extra_covariance is None else self.covariance + extra_covariance
        return float(math.sqrt(max(e @ np.linalg.solve(S, e), 0.0)))

    def region(self, n_std: float = 1.0) -> Ellipsoid:
        """The n_std covariance ellipsoid C (center, unit axes as columns, radii in m)."""
        w, V = np.linalg.eigh(self.covariance)
        return Ellipsoid(center=self.mean, axes=V, radii=n_std * np.sqrt(np.clip(w, 0.0, None)))

    def contains(self, p: ArrayLike, n_std: float = 1.0) -> bool:
        """Whether p lies in the n_std region: Mahalanobis distance <= n_std."""
        return self.mahalanobis(p) <= n_std

    def distance_to_region(self, p: ArrayLike, n_std: float = 1.0) -> float:
        """Signed distance (m) from p to the n_std ellipsoid boundary along the line to the centre.

        With e = p - c and m its Mahalanobis length, the boundary point on that
        line is c + e n_std / m, so the distance is |e| (1 - n_std / m):
        negative inside, 0 on the boundary. At the centre itself (no line) it
        is minus the smallest semi-axis.
        """
        e = _vec3(p, "p") - self.mean
        norm = float(np.linalg.norm(e))
        m = self.mahalanobis(p)
        if m <= 1e-12 * max(n_std, 1e-300) or norm == 0.0:
            return -float(self.region(n_std).radii.min())
        return norm * (1.0 - n_std / m)

    def entry_distance(self, p: ArrayLike, direction: ArrayLike, n_std: float = 1.0) -> Optional[float]:
        """Smallest s >= 0 (m) with p + s d/|d| in the n_std region, or None (`entry_distance`)."""
        return entry_distance(self.mean, self.covariance, p, direction, n_std)

    # ---------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-able state (parameters and current mean / covariance)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "position": self.position.tolist(),
            "std": self.std0.tolist(),
            "process_std": self.process_std,
            "R": self.R.tolist(),
            "widen_factor": self.widen_factor,
            "segment": self.segment,
            "mean": self.mean.tolist(),
            "covariance": self.covariance.tolist(),
            "n_updates": self.n_updates_,
            "n_widened": self.n_widened_,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ContactBelief":
        """Inverse of `to_dict`."""
        belief = cls(
            data["name"], data["kind"], data["position"], data["std"],
            process_std=data.get("process_std", DEFAULT_PROCESS_STD),
            R=data.get("R"), widen_factor=data.get("widen_factor", DEFAULT_WIDEN_FACTOR),
            segment=data.get("segment"),
        )
        if "mean" in data:
            belief.filter_.x = _vec3(data["mean"], "mean").reshape(3, 1)
        if "covariance" in data:
            P = np.asarray(data["covariance"], dtype=float)
            if P.shape != (3, 3):
                raise ValueError(f"covariance must be 3 x 3, got shape {P.shape}")
            belief.filter_.P = P
        belief.n_updates_ = int(data.get("n_updates", 0))
        belief.n_widened_ = int(data.get("n_widened", 0))
        return belief

    def __repr__(self) -> str:
        m = np.array2string(self.mean, precision=4)
        s = np.array2string(self.std, precision=4)
        return f"ContactBelief({self.name!r}, {self.kind!r}, mean={m}, std={s})"


class ContactBeliefs:
    """The beliefs over a task's contact locations (`sec:probform-kf-pred`), in insertion order.
    The parameters are the defaults for the beliefs this set creates.

    Parameters
    ----------
    process_std, R, widen_factor : see `ContactBelief`.
    gate_n_std : association gate (Mahalanobis, on the innovation covariance P + R).
    region_n_std : n of the anticipated regions used by `nearest_ahead` / `next_along`.
    discovery_std : initial std (m) of a belief `discover`ed from an unexplained contact.
    moved_gate_m : distance (m) within which a contact the gate refuses is a known one, moved.

    Learned attributes: `beliefs_` (name -> ContactBelief), `felt_` (names felt
    in the current trial), `n_trials_` (completed trials).
    """

    def __init__(
        self,
        *,
        process_std: float = DEFAULT_PROCESS_STD,
        R: Any = None,
        widen_factor: float = DEFAULT_WIDEN_FACTOR,
        gate_n_std: float = DEFAULT_GATE_N_STD,
        region_n_std: float = REGION_N_STD,
        discovery_std: float = DEFAULT_DISCOVERY_STD,
        moved_gate_m: float = DEFAULT_MOVED_GATE_M,
    ) -> None:
        if not gate_n_std > 0 or not region_n_std > 0 or not discovery_std > 0:
            raise ValueError("gate_n_std, region_n_std and discovery_std must be > 0")
        if not (moved_gate_m >= 0 and math.isfinite(moved_gate_m)):
            raise ValueError(f"moved_gate_m must be finite and >= 0, got {moved_gate_m}")
        if not widen_factor > 1:
            raise ValueError(f"widen_factor must be > 1, got {widen_factor}")
        if not (process_std >= 0 and math.isfinite(process_std)):
            raise ValueError(f"process_std must be finite and >= 0, got {process_std}")
        self.process_std = float(process_std)
        self.R = _as_R(R)
        self.widen_factor = float(widen_factor)
        self.gate_n_std = float(gate_n_std)
        self.region_n_std = float(region_n_std)
        self.discovery_std = float(discovery_std)
        self.moved_gate_m = float(moved_gate_m)
        self.beliefs_: dict[str, ContactBelief] = {}
        self.felt_: set[str] = set()
        self.n_trials_ = 0

    @classmethod
    def from_expected(cls, contacts: Iterable[Any], **params: Any) -> "ContactBeliefs":
        """Build from expected contacts: dicts or objects (e.g. `scenario.ExpectedContact`)
        with `name`, `kind`, `position`, `std` and optionally `segment`."""
        beliefs = cls(**params)
        for c in contacts:
            beliefs.add(beliefs._new(_get(c, "name"), _get(c, "kind"), _get(c, "position"), _get(c, "std"),
                                     _get(c, "segment")))
        return beliefs

    def _new(self, name: str, kind: str, position: ArrayLike, std: Any,
             segment: Optional[int] = None) -> ContactBelief:
        return ContactBelief(name, kind, position, std, process_std=self.process_std, R=self.R,
                             widen_factor=self.widen_factor, segment=segment)

    def add(self, belief: ContactBelief) -> ContactBelief:
        """Add a belief (its name must be new)."""
        if belief.name in self.beliefs_:
            raise ValueError(f"a contact belief named {belief.name!r} already exists")
        self.beliefs_[belief.name] = belief
        return belief

    # container protocol
    def __len__(self) -> int:
        return len(self.beliefs_)

    def __iter__(self) -> Iterator[ContactBelief]:
        return iter(list(self.beliefs_.values()))

    def __getitem__(self, name: str) -> ContactBelief:
        return self.beliefs_[name]

    def __contains__(self, name: object) -> bool:
        return name in self.beliefs_

    @property
    def names(self) -> list[str]:
        return list(self.beliefs_)

    # ------------------------------------------------------------ anticipation
    def _candidates(self, kinds: Optional[Iterable[str]], exclude: Iterable[str]) -> list[ContactBelief]:
        kinds = None if kinds is None else set([kinds] if isinstance(kinds, str) else kinds)
        exclude = set(exclude)
        return [b for b in self.beliefs_.values()
                if b.name not in exclude and (kinds is None or b.kind in kinds)]

    def nearest_ahead(self, p: ArrayLike, direction: ArrayLike, n_std: Optional[float] = None,
                      **options) -> Optional[ContactBelief]:
        """The next anticipated contact along the motion: the belief whose n_std region the ray
        p + s d, s >= 0, enters first, or None (`options` as for `ahead`). A region containing
        p counts as entered at s = 0; pass the contacts already felt this trial in `exclude`."""
        hit = self.ahead(p, direction, n_std, **options)
        return hit[0][1] if hit else None

    def ahead(
        self,
        p: ArrayLike,
        direction: ArrayLike,
        n_std: Optional[float] = None,
        *,
        max_distance: float = math.inf,
        kinds: Optional[Iterable[str]] = None,
        exclude: Iterable[str] = (),
    ) -> list[tuple[float, ContactBelief]]:
        """All (entry distance s in m, belief) pairs the ray enters, nearest first."""
        n = self.region_n_std if n_std is None else n_std
        out = []
        for b in self._candidates(kinds, exclude):
            s = b.entry_distance(p, direction, n)
            if s is not None and s <= max_distance:
                out.append((s, b))
        out.sort(key=lambda sb: sb[0])
        return out

    def next_along(
        self,
        path: ArrayLike,
        current_index: int = 0,
        n_std: Optional[float] = None,
        *,
        kinds: Optional[Iterable[str]] = None,
        exclude: Iterable[str] = (),
    ) -> Optional[tuple[ContactBelief, int, float]]:
        """The first belief whose region the polyline path[current_index:] (N x 3 waypoints) enters.

        Returns (belief, segment index i, distance along segment i from path[i] in m) or None.
        """
        pts = np.asarray(path, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"path must be N x 3, got shape {pts.shape}")
        for i in range(max(current_index, 0), len(pts) - 1):
            seg = pts[i + 1] - pts[i]
            length = float(np.linalg.norm(seg))
            if length == 0.0:
                continue
            hit = self.ahead(pts[i], seg, n_std, max_distance=length, kinds=kinds, exclude=exclude)
            if hit:
                return hit[0][1], i, hit[0][0]
        return None

    # ------------------------------------------------------ trial bookkeeping
    def associate(
        self, p: ArrayLike, kind: Optional[str] = None, gate_n_std: Optional[float] = None,
        R: Any = None, segment: Optional[int] = None,
    ) -> Optional[ContactBelief]:
        """The belief that explains a contact felt at p: the smallest Mahalanobis distance on the
        innovation covariance P + R, if <= gate_n_std (and of the same kind when given); else None.
        A contact felt in plan segment `segment` is explained only by beliefs of that segment (or
        of no known segment)."""
        gate = self.gate_n_std if gate_n_std is None else float(gate_n_std)
        kinds = None if kind is None else [kind]
        return self._by_gate(p, [b for b in self._candidates(kinds, ()) if _in_segment(b, segment)], gate, R)

    def associate_moved(self, p: ArrayLike, kind: str, segment: Optional[int] = None) -> Optional[ContactBelief]:
        """The belief a contact felt at p is, moved: the nearest of `kind` (and of `segment`, as
        in `associate`) not yet felt in this trial, within `moved_gate_m` of p; else None."""
        return self._by_distance(_vec3(p, "p"), [b for b in self._candidates([kind], self.felt_)
                                                 if _in_segment(b, segment)])

    def associate_passed(self, p: ArrayLike, kind: str, R: Any = None,
                         segment: Optional[int] = None) -> Optional[tuple[ContactBelief, bool]]:
        """The belief of an earlier plan segment, not yet felt in this trial, that a contact felt
        in `segment` is: that segment ended without meeting it (the contact moved beyond the
        plan's reach there, and a later segment's motion or force control met it). By the gate as
        in `associate` (moved False), else the nearest within `moved_gate_m` (moved True); None
        when the segment is unknown or no such belief is near."""
        if segment is None:
            return None
        p = _vec3(p, "p")
        passed = [b for b in self._candidates([kind], self.felt_) if b.segment is not None and b.segment < segment]
        if (b := self._by_gate(p, passed, self.gate_n_std, R)) is not None:
            return b, False
        return None if (b := self._by_distance(p, passed)) is None else (b, True)

    @staticmethod
    def _by_gate(p, candidates: Iterable[ContactBelief], gate: float, R: Any) -> Optional[ContactBelief]:
        """The candidate of smallest Mahalanobis distance on P + R, if <= gate (the first of equals)."""
        best, best_d = None, math.inf
        for b in candidates:
            d = b.mahalanobis(p, b.R if R is None else _as_R(R))
            if d <= gate and d < best_d:
                best, best_d = b, d
        return best

    def _by_distance(self, p: np.ndarray, candidates: Iterable[ContactBelief]) -> Optional[ContactBelief]:
        """The candidate nearest p within `moved_gate_m` (the last of equals)."""
        best, best_d = None, self.moved_gate_m
        for b in candidates:
            d = float(np.linalg.norm(p - b.mean))
            if d <= best_d:
                best, best_d = b, d
        return best

    def explain(self, p: ArrayLike, kind: str, R: Any = None,
                segment: Optional[int] = None) -> tuple[Optional[ContactBelief], bool]:
        """(belief, moved) for a contact of `kind` felt at p in `segment`: `associate`, else
        `associate_moved`, else `associate_passed`; (None, False) when none is (a new contact)."""
        if (b := self.associate(p, kind, R=R, segment=segment)) is not None:
            return b, False
        if (b := self.associate_moved(p, kind, segment)) is not None:
            return b, True
        return self.associate_passed(p, kind, R, segment) or (None, False)

    def discover(self, name: Optional[str], kind: str, p: ArrayLike,
                 std: Union[float, ArrayLike, None] = None, segment: Optional[int] = None) -> ContactBelief:
        """A new belief centred on an unexplained felt contact at p (std default `discovery_std`),
        anticipated from the next trial on. `name=None` picks "discovered_<k>"."""
        if name is None:
            k = 1
            while f"discovered_{k}" in self.beliefs_:
                k += 1
            name = f"discovered_{k}"
        return self.add(self._new(name, kind, p, self.discovery_std if std is None else std, segment))

    def start_trial(self) -> None:
        """Begin a trial: every belief predicts one trial of process noise; clears `felt_`."""
        for b in self.beliefs_.values():
            b.predict()
        self.felt_ = set()

    def record_contact(self, p: ArrayLike, kind: str, R: Any = None, name: Optional[str] = None,
                       segment: Optional[int] = None) -> tuple[ContactBelief, bool, bool]:
        """A contact change of `kind` felt at p: update the belief that explains it, relocate the
        one it is if it moved, or discover one. Returns (belief, is_new, moved) and marks it felt
        in this trial."""
        b, moved = self.explain(p, kind, R, segment)
        return self.record_explained(b, moved, p, kind, R, name, segment)

    def record_explained(self, b: Optional[ContactBelief], moved: bool, p: ArrayLike, kind: str, R: Any = None,
                         name: Optional[str] = None, segment: Optional[int] = None) -> tuple[ContactBelief, bool, bool]:
        """`record_contact` with the (belief, moved) that `explain` gave for it."""
        new = b is None
        if new:
            b = self.discover(name, kind, p, segment=segment)
        elif moved:
            b.relocate(p, R)
        else:
            b.update(p, R)
        self.felt_.add(b.name)
        return b, new, moved

    def end_of_trial(self, felt_names: Optional[Iterable[str]] = None,
                     factor: Optional[float] = None) -> list[str]:
        """Widen (P <- factor P) every belief not felt in the trial; returns their names.

        `felt_names` defaults to the contacts recorded by `record_contact` since `start_trial`."""
        felt = set(self.felt_ if felt_names is None else felt_names)
        unknown = felt - set(self.beliefs_)
        if unknown:
            raise KeyError(f"unknown contact names: {sorted(unknown)}")
        widened = [n for n, b in self.beliefs_.items() if n not in felt]
        for n in widened:
            self.beliefs_[n].widen(factor)
        self.felt_ = set()
        self.n_trials_ += 1
        return widened

    # ---------------------------------------------------------- serialisation
    def params(self) -> dict[str, Any]:
        """The constructor's parameters (to build the same set from an array)."""
        return {"process_std": self.process_std, "R": self.R, "widen_factor": self.widen_factor,
                "gate_n_std": self.gate_n_std, "region_n_std": self.region_n_std,
                "discovery_std": self.discovery_std, "moved_gate_m": self.moved_gate_m}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able state."""
        return {
            "process_std": self.process_std,
            "R": self.R.tolist(),
            "widen_factor": self.widen_factor,
            "gate_n_std": self.gate_n_std,
            "region_n_std": self.region_n_std,
            "discovery_std": self.discovery_std,
            "moved_gate_m": self.moved_gate_m,
            "n_trials": self.n_trials_,
            "beliefs": [b.to_dict() for b in self.beliefs_.values()],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ContactBeliefs":
        """Inverse of `to_dict`."""
        keys = ("process_std", "R", "widen_factor", "gate_n_std", "region_n_std", "discovery_std", "moved_gate_m")
        beliefs = cls(**{k: data[k] for k in keys if k in data})
        for b in data.get("beliefs", []):
            beliefs.add(ContactBelief.from_dict(b))
        beliefs.n_trials_ = int(data.get("n_trials", 0))
        return beliefs

    def to_array(self, expected_names: Sequence[str], capacity: int = MAX_CONTACTS) -> np.ndarray:
        """The beliefs as the fixed-size vector of `belief_layout(capacity)`. The names are not in
        it: the first ones are `expected_names`, the rest `belief_name(i, expected_names)`."""
        if len(self.beliefs_) > capacity:
            raise ValueError(f"contact beliefs: {len(self.beliefs_)} contacts exceed the capacity {capacity} "
                             "(expected + discovered); raise max_contacts")
        L = belief_layout(capacity)
        x = L.zeros()
        L.set(x, "segment", np.full(capacity, -1.0))
        for i, b in enumerate(self.beliefs_.values()):
            if b.name != belief_name(i, expected_names):
                raise ValueError(f"contact belief {i} is named {b.name!r}, expected "
                                 f"{belief_name(i, expected_names)!r}")
            for name, value in (("active", 1.0), ("kind", CONTACT_KINDS.index(b.kind)),
                                ("segment", -1 if b.segment is None else b.segment), ("position", b.position),
                                ("std", b.std0), ("mean", b.filter_.x.reshape(3)), ("covariance", b.filter_.P),
                                ("n_updates", b.n_updates_), ("n_widened", b.n_widened_)):
                L.view(x, name)[i] = value
        L.set(x, "n_trials", self.n_trials_)
        return x

    @classmethod
    def from_array(cls, x: np.ndarray, expected_names: Sequence[str], **params: Any) -> "ContactBeliefs":
        """Inverse of `to_array` (`params` as for the constructor)."""
        x = np.asarray(x, dtype=float)
        per_contact = belief_layout(2).size - belief_layout(1).size
        L = belief_layout((len(x) - 1) // per_contact)
        if L.size != len(x):
            raise ValueError(f"a belief array has 1 + {per_contact} values per contact, got {len(x)}")
        beliefs = cls(**params)
        g = {name: L.view(x, name) for name in L.names}
        for i in np.flatnonzero(g["active"] > 0):
            b = beliefs.add(beliefs._new(belief_name(i, expected_names), CONTACT_KINDS[int(g["kind"][i])],
                                         g["position"][i], g["std"][i],
                                         None if g["segment"][i] < 0 else int(g["segment"][i])))
            b.filter_.x = g["mean"][i].reshape(3, 1).copy()
            b.filter_.P = g["covariance"][i].copy()
            b.n_updates_, b.n_widened_ = int(g["n_updates"][i]), int(g["n_widened"][i])
        beliefs.n_trials_ = int(g["n_trials"][0])
        return beliefs

    def __repr__(self) -> str:
        return f"ContactBeliefs({list(self.beliefs_.values())!r})"


@functools.lru_cache(maxsize=None)      # a Layout is built once per size (it costs ~20 µs)
def belief_layout(capacity: int = MAX_CONTACTS) -> Layout:
    """The named parts of a fixed-size belief array of `capacity` contacts: per contact `active`
    (0/1), `kind` (index in CONTACT_KINDS), `segment` (-1: unknown), the prior `position` and
    `std`, the Kalman `mean` and `covariance`, `n_updates`, `n_widened`; and `n_trials`."""
    n = int(capacity)
    return Layout(active=n, kind=n, segment=n, position=(n, 3), std=(n, 3), mean=(n, 3),
                  covariance=(n, 3, 3), n_updates=n, n_widened=n, n_trials=1)


def belief_name(index: int, expected_names: Sequence[str]) -> str:
    """The name of belief `index`: an expected contact's, else "discovered_<k>" (k from 1), as
    `ContactBeliefs.discover` names them."""
    n = len(expected_names)
    return str(expected_names[index]) if index < n else f"discovered_{index - n + 1}"


def first_ahead(x: np.ndarray, p: ArrayLike, direction: ArrayLike, n_std: float,
                skip: np.ndarray, kind: Optional[int] = None) -> Optional[tuple[int, float]]:
    """(index, entry distance s in m) of the belief of array x whose n_std region the ray p + s d,
    s >= 0, enters first (the lowest index among equals, as `ContactBeliefs.ahead` orders them),
    or None. Beliefs with `skip[i]` and, given `kind`, of another kind are left out.

    Per control tick: the numbers of `entry_distance` belief by belief, bit for bit, with numpy's
    solve for all candidates at once between two compiled kernels."""
    candidates, covs, rhs, problem = _rays(x, *_belief_offsets(len(skip)), _as3(p, "p"), _as3(direction, "direction"),
                                           np.asarray(skip, dtype=bool), -1 if kind is None else int(kind))
    if problem:
        raise ValueError((f"direction must be 3 finite numbers, got {direction!r}", "direction must be non-zero",
                          f"p must be 3 finite numbers, got {p!r}")[problem - 1])
    if candidates.size == 0:
        return None
    i, s = _nearest_entry(candidates, rhs, _solve_each(covs, rhs), n_std**2)
    return None if i < 0 else (int(i), float(s))


@functools.lru_cache(maxsize=None)
def _belief_offsets(capacity: int) -> tuple[int, int, int, int]:
    """Where `active`, `kind`, `mean` and `covariance` start in a belief array (`_rays`)."""
    S = belief_layout(capacity).slices
    return S["active"].start, S["kind"].start, S["mean"].start, S["covariance"].start


def _as3(x: ArrayLike, what: str) -> np.ndarray:
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{what} must be 3 finite numbers, got {x!r}")
    return v


@njit(cache=True)
def _rays(x, active_at, kind_at, mean_at, cov_at, p, direction, skip, kind):
    """first_ahead's candidates (active, not skipped, of `kind` unless it is -1: indices), their
    covariances (k, 1, 3, 3: broadcast against both right-hand sides) and right-hand sides
    [e = p - mean, d] (k, 2, 3), d the unit direction (normalised as np.linalg.norm does), and a
    problem code (0: none; 1 direction not finite, 2 zero, 3 p not finite: checked only when there
    are candidates, as entry_distance checks)."""
    n = len(skip)
    candidates = np.array([i for i in range(n) if x[active_at + i] != 0.0 and not skip[i]
                           and (kind < 0 or int(x[kind_at + i]) == kind)], dtype=np.int64)
    k = candidates.size
    covs, rhs = np.empty((k, 1, 3, 3)), np.empty((k, 2, 3))
    if k == 0:
        return candidates, covs, rhs, 0
    if not (math.isfinite(direction[0]) and math.isfinite(direction[1]) and math.isfinite(direction[2])):
        return candidates, covs, rhs, 1
    nd = math.sqrt(0.0 + direction[0] * direction[0] + direction[1] * direction[1] + direction[2] * direction[2])
    if nd == 0.0:
        return candidates, covs, rhs, 2
    if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
        return candidates, covs, rhs, 3
    for r in range(k):
        i = candidates[r]
        for a in range(3):
            rhs[r, 0, a] = p[a] - x[mean_at + 3 * i + a]
            rhs[r, 1, a] = direction[a] / nd
            for b in range(3):
                covs[r, 0, a, b] = x[cov_at + 9 * i + 3 * a + b]
    return candidates, covs, rhs, 0


@njit(cache=True)
def _nearest_entry(candidates, rhs, M, n2):
    """(index, s) of the nearest entry (the first among equals), or (-1, NaN): the roots of
    `entry_distance` from its solves M = [P^-1 e, P^-1 d], the dots summed as numpy's (from 0.0)."""
    best_i, best_s = -1, math.nan
    for r in range(candidates.size):
        e, d, Me, Md = rhs[r, 0], rhs[r, 1], M[r, 0], M[r, 1]
        s = _entry_root(0.0 + e[0] * Me[0] + e[1] * Me[1] + e[2] * Me[2] - n2,
                        0.0 + d[0] * Md[0] + d[1] * Md[1] + d[2] * Md[2],
                        0.0 + d[0] * Me[0] + d[1] * Me[1] + d[2] * Me[2])
        if not math.isnan(s) and (best_i < 0 or s < best_s):
            best_i, best_s = candidates[r], s
    return best_i, best_s
