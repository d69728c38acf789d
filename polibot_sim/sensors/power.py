"""Drive-motor current sensors and the battery monitor."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MotorCurrents:
    stamp: float
    current: np.ndarray  # A [left, right], armature currents (negative when the motor brakes/regenerates)


@dataclass
class BatteryReading:
    stamp: float
    voltage: float  # V, terminal voltage
    current: float  # A, overall drain (electronics + motors), positive discharging


class CurrentSensors:
    """The twin's motor currents plus white noise N(0, sensors.current_noise^2)."""

    def __init__(self, twin, cfg, rng: np.random.Generator | None):
        self.twin = twin
        self.rng = rng
        self.sigma = float(cfg["sensors.current_noise"])

    def read(self) -> MotorCurrents:
        _, i = self.twin.electrical()  # in speed mode the twin computes them on demand
        if self.rng is not None:
            i = i + self.rng.normal(0.0, self.sigma, 2)
        return MotorCurrents(self.twin.time, i)


class BatteryMonitor:
    """Terminal voltage and drain current of the twin's battery (the config gives no noise for them: exact)."""

    def __init__(self, twin):
        self.twin = twin

    def read(self) -> BatteryReading:
        self.twin.electrical()  # brings the battery up to date in speed mode
        b = self.twin.battery
        return BatteryReading(self.twin.time, float(b.V_term), float(b.current))
