"""Sprocket encoders: the motor-shaft encoder seen at the sprocket, counts_per_rev x gear_ratio per revolution."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class EncoderReading:
    stamp: float  # simulation time, s
    counts: np.ndarray  # int64 [left, right]
    position: np.ndarray  # rad [left, right], quantised (a whole number of counts)
    velocity: np.ndarray  # rad/s [left, right]: counts moved since the last read over the time since it


class Encoders:
    """Incremental encoders on both sprockets.

    ``counts = floor(angle * N / 2 pi)`` with ``N = encoder_counts_per_rev * gear_ratio``; the position is
    ``counts * 2 pi / N`` (so it lags the true angle by less than one count).  The velocity is the count
    difference over the time since the previous read, as the robot's firmware does; the first read after a
    reset (no previous sample) gives the sprocket speed itself.  Encoders have no noise beyond quantisation.
    """

    def __init__(self, twin, cfg):
        self.twin = twin
        self.counts_per_rev = float(cfg["sensors.encoder_counts_per_rev"]) * float(cfg["drive.gear_ratio"])
        self.step = 2.0 * math.pi / self.counts_per_rev  # rad per count at the sprocket
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[float, np.ndarray, tuple[int, int]] | None = None  # time, counts (array, ints)

    def quantise(self, angle) -> np.ndarray:
        return np.floor(np.asarray(angle, dtype=float) / self.step).astype(np.int64)

    def read(self) -> EncoderReading:
        tw = self.twin
        t = tw.time
        step = self.step
        a0, a1 = tw.sprocket_angle().tolist()
        if not (math.isfinite(a0) and math.isfinite(a1)):  # a diverged state: numpy's (garbage) integers
            return self._read_numpy(t)
        # on Python numbers (exact integers; the same floating-point operations as the array form)
        c0, c1 = math.floor(a0 / step), math.floor(a1 / step)
        prev = self._prev
        if prev is not None and t > prev[0]:
            dt = t - prev[0]
            p0, p1 = prev[2]
            vel = np.array([(c0 - p0) * step / dt, (c1 - p1) * step / dt])
        else:
            vel = tw.sprocket_speed()
        counts = np.array([c0, c1], dtype=np.int64)
        self._prev = (t, counts, (c0, c1))
        return EncoderReading(t, counts, np.array([c0 * step, c1 * step]), vel)

    def _read_numpy(self, t: float) -> EncoderReading:
        tw = self.twin
        counts = self.quantise(tw.sprocket_angle())
        if self._prev is not None and t > self._prev[0]:
            vel = (counts - self._prev[1]) * self.step / (t - self._prev[0])
        else:
            vel = tw.sprocket_speed()
        self._prev = (t, counts, tuple(counts.tolist()))
        return EncoderReading(t, counts, counts * self.step, vel)
