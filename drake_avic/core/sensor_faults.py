"""Faults of the force–torque sensor, the `faults:` section of a scenario (numpy only).

What a real sensor and its driver do wrong, injected between the physics and the controller
(`systems/wrench_sensor.py` applies them, in this order, to each sample, except that a lost sample
is dropped as it comes in: the delay line does not advance):

1. an offset: a constant bias plus a linear drift in time (`offset`);
2. noise bursts: windows of extra Gaussian noise on top of the sensor's own (`burst_std`);
3. (the sensor's spikes and low-pass filter, `sensor:`);
4. a transport delay of whole samples (`delay_samples`);
5. lost samples: every `drop_every`-th sample, and every sample inside a `stale` window, is
   not delivered and the last one is held (`held`).
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

import numpy as np


@dataclass
class FaultWindow:
    """A time window [start_s, start_s + duration_s)."""

    start_s: float = 0.0
    duration_s: float = 0.0

    def contains(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


@dataclass
class NoiseBurst(FaultWindow):
    """Extra white noise (standard deviations) within the window."""

    force_std_N: float = 0.0
    torque_std_Nm: float = 0.0


@dataclass
class SensorFaults:
    """The faults of the wrench sensor (all off by default)."""

    force_bias_N: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    torque_bias_Nm: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    force_drift_N_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])   # N per second
    noise_bursts: list[NoiseBurst] = field(default_factory=list)
    stale: list[FaultWindow] = field(default_factory=list)   # the driver repeats its last sample
    drop_every: int = 0                                      # every n-th sample lost (0: none)
    delay_s: float = 0.0                                     # transport delay (whole samples)

    @property
    def any(self) -> bool:
        """Whether any sensor fault is on (the fields of this class only: a subclass may add others)."""
        return any(getattr(self, f.name) != f.default_factory() if f.default is MISSING else
                   getattr(self, f.name) != f.default for f in fields(SensorFaults))

    @property
    def noisy(self) -> bool:
        """Whether a burst needs a noise stream."""
        return any(b.force_std_N > 0 or b.torque_std_Nm > 0 for b in self.noise_bursts)

    def offset(self, t: float) -> np.ndarray:
        """Bias plus drift at time t: [force (3), torque (3)]."""
        force = np.asarray(self.force_bias_N, dtype=float) + t * np.asarray(self.force_drift_N_s, dtype=float)
        return np.concatenate([force, np.asarray(self.torque_bias_Nm, dtype=float)])

    def burst_std(self, t: float) -> np.ndarray:
        """The extra noise standard deviations at time t (6)."""
        std = np.zeros(6)
        for burst in self.noise_bursts:
            if burst.contains(t):
                std[:3] += burst.force_std_N
                std[3:] += burst.torque_std_Nm
        return std

    def held(self, t: float, sample: int) -> bool:
        """Whether sample number `sample` (at time t) is lost, so the last one is held."""
        if self.drop_every > 0 and sample > 0 and sample % self.drop_every == 0:
            return True
        return any(w.contains(t) for w in self.stale)

    def delay_samples(self, period_s: float) -> int:
        """The delay in samples of `period_s`."""
        return int(round(self.delay_s / period_s))
