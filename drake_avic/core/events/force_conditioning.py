"""The sensed force as the event detectors see it: low-passed, with its noise floor (numpy only).

The collision and mode detectors judge force changes of a newton or two. White
sensor noise of 1–2 N per sample crosses such thresholds at every few ticks
(a false onset, a "force jump"), while thresholds raised for the worst case
would hide the slow impacts the approach-speed learner aims for. So the
detectors see the force through a first-order low-pass filter (time constant
`FILTER_TIME_S`, gain a = 1 − exp(−dt/τ)), and every threshold they use is
raised to a multiple of the noise floor σ, the per-axis standard deviation of
the filtered force's noise, where that is larger than its clean value.

σ is estimated online from the raw samples' first differences: for white
noise of per-axis std σ_raw, each axis's difference has std √2 σ_raw, so
E(|ΔFx| + |ΔFy| + |ΔFz|) = (6/√π) σ_raw, and the filter passes
σ = σ_raw √(a / (2 − a)). The average is the plain mean of the differences until it has
`NOISE_WINDOW_S` of them, an exponential one after: started at 0 it would read the noise 14 %
low a second into a trial, and the mode detector's free-space batch would take noise for contact.
The contact dynamics change the force by far less
than the noise from one tick to the next. An impact's few tens of large
differences are brief against the estimate's window (`NOISE_WINDOW_S`, an
exponential average), and an average of absolute values, not of squares,
keeps them from dominating: a noise-free 84 N impact raised the squares'
estimate to σ = 0.35 N.

A sensor with its own first-order low-pass filter (`sensor.cutoff_hz`, gain
a_s: y_k = y_{k−1} + a_s (x_k − y_{k−1})) reads an impact low, 3× at 1 Hz: the
filter is undone first, x_k = y_{k−1} + (y_k − y_{k−1}) / a_s, exact for that
filter, so an impact is measured at its force and the noise, added before the
sensor's filter, comes back as it was (then the low-pass above takes it out).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_avic.core.layout import Layout

__all__ = ["FILTER_TIME_S", "NOISE_WINDOW_S", "ForceConditioner"]

#: Time constant of the detectors' low-pass filter (s): about 30 Hz, a 5 ms delay.
FILTER_TIME_S = 0.005
#: Averaging time of the noise-floor estimate (s).
NOISE_WINDOW_S = 0.5


class ForceConditioner:
    """The filter and the noise floor over a fixed-size memory (`layout`: `filtered` (3),
    `measured` (3, the last sample as read), `previous` (3, the last sample with the sensor's
    filter undone), `diff_size` (the average Σ|ΔF|), `samples` (taken so far)). `update_in_place(x, F)`
    takes one sample; `noise_std(x)` is σ. `sensor_gain` is a_s (1: the sensor has no filter)."""

    def __init__(self, dt: float, filter_time_s: float = FILTER_TIME_S,
                 noise_window_s: float = NOISE_WINDOW_S, sensor_gain: float = 1.0) -> None:
        for name, value in (("dt", dt), ("filter_time_s", filter_time_s), ("noise_window_s", noise_window_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"force conditioning: {name} must be finite and > 0, got {value}")
        if not 0.0 < sensor_gain <= 1.0:
            raise ValueError(f"force conditioning: sensor_gain must be in (0, 1], got {sensor_gain}")
        self.gain = 1.0 - math.exp(-dt / filter_time_s)
        self.noise_gain = min(1.0, dt / noise_window_s)
        self.sensor_gain = float(sensor_gain)
        self._passed = math.sqrt(self.gain / (2.0 - self.gain))     # std of filtered white noise / its input's
        self.layout = Layout(filtered=3, measured=3, previous=3, diff_size=1, samples=1)

    def initial_memory(self) -> np.ndarray:
        return self.layout.zeros()

    def update_in_place(self, x: np.ndarray, F: np.ndarray) -> None:
        """One raw sample F (3) into memory x; a non-finite sample is skipped (the last one holds)."""
        _condition(x, np.ascontiguousarray(F, dtype=float)[:3], self.gain, self.noise_gain, self.sensor_gain)

    def filtered(self, x: np.ndarray) -> np.ndarray:
        return x[:3]

    def noise_std(self, x: np.ndarray) -> float:
        """σ: the per-axis noise std of the filtered force (N)."""
        return self.raw_noise_std(x) * self._passed

    def raw_noise_std(self, x: np.ndarray) -> float:
        """The per-axis noise std of the samples themselves (with the sensor's filter undone; N)."""
        return x[9] * (math.sqrt(math.pi) / 6.0)


@njit(cache=True)
def _condition(x: np.ndarray, F: np.ndarray, gain: float, noise_gain: float, sensor_gain: float) -> None:
    """One sample into x = [filtered (3), measured (3), previous (3), diff_size, samples]."""
    for c in range(3):
        if not math.isfinite(F[c]):
            return
    if x[10] == 0.0:                    # the first sample: everything starts on it, no difference yet
        for c in range(3):
            x[c] = x[3 + c] = x[6 + c] = F[c]
        x[10] = 1.0
        return
    size = 0.0
    for c in range(3):
        raw = x[3 + c] + (F[c] - x[3 + c]) / sensor_gain          # the sensor's filter undone
        size += abs(raw - x[6 + c])
        x[c] += gain * (raw - x[c])
        x[3 + c], x[6 + c] = F[c], raw
    x[9] += max(noise_gain, 1.0 / x[10]) * (size - x[9])      # x[10] differences, this one included
    x[10] += 1.0
