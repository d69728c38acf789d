"""DC drive motor with gearbox, and the battery (constants assumed: see config ``drive``).

Per side, at the sprocket (gear ratio G, efficiency eta, motor constants
k_t, k_e, armature resistance R):

    omega_m = G omega_s,  i = (V - k_e omega_m) / R,  T_s = eta G k_t (i - i_0 sign(omega))

The torque law is linear in V and omega, so it runs inside MuJoCo as a
``general`` actuator (gain eta G k_t / R on the voltage, bias
-eta G^2 k_t k_e / R on the sprocket speed); this module gives the same law
in Python for the currents, the inverse (current from a servo torque) and the
battery.  Battery: V_term = V_0 - R_b I, I = electronics + sum of motor
input powers / V_term.  PWM duty d in [-1, 1] gives V = d V_term.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorConstants:
    k_t: float
    k_e: float
    R: float
    i0: float
    G: float
    eta: float

    @classmethod
    def from_config(cls, cfg) -> "MotorConstants":
        return cls(cfg["drive.motor_torque_constant"], cfg["drive.motor_back_emf"], cfg["drive.motor_resistance"],
                   cfg["drive.motor_no_load_current"], cfg["drive.gear_ratio"], cfg["drive.efficiency"])

    def current_from_voltage(self, V, omega_s):
        """Armature current (A) for terminal voltage V and sprocket speed omega_s (rad/s)."""
        return (np.asarray(V) - self.k_e * self.G * np.asarray(omega_s)) / self.R

    def sprocket_torque(self, V, omega_s):
        """Sprocket torque (N m) of the voltage-driven motor (the MuJoCo actuator's law)."""
        return self.eta * self.G * self.k_t * self.current_from_voltage(V, omega_s)

    def current_from_torque(self, T_s, omega_s):
        """Current needed for sprocket torque T_s at speed omega_s, with the no-load current."""
        T_s = np.asarray(T_s, dtype=float)
        # no-load current with a smooth sign (0.5 rad/s), so a sprocket at rest does not flicker +-i0
        return T_s / (self.eta * self.G * self.k_t) + self.i0 * np.tanh(np.asarray(omega_s) / 0.5)

    def voltage_for(self, T_s, omega_s):
        return self.R * (np.asarray(T_s) / (self.eta * self.G * self.k_t)) + self.k_e * self.G * np.asarray(omega_s)


@dataclass
class Battery:
    V0: float
    R: float
    i_elec: float
    V_term: float = 0.0
    current: float = 0.0

    @classmethod
    def from_config(cls, cfg) -> "Battery":
        b = cls(cfg["drive.battery_voltage"], cfg["drive.battery_resistance"], cfg["drive.electronics_current"])
        b.V_term = b.V0
        b.current = b.i_elec
        return b

    def update(self, motor_voltages, motor_currents) -> None:
        """Drain current from the motors' electrical input power (regeneration returns current)."""
        p = float(np.sum(np.asarray(motor_voltages) * np.asarray(motor_currents)))
        # Solve V_term = V0 - R I, I = i_elec + p / V_term  (quadratic in V_term; take the physical root)
        a, b_, c = 1.0, -(self.V0 - self.R * self.i_elec), self.R * p
        disc = max(b_ * b_ - 4 * a * c, 0.0)
        self.V_term = (-b_ + np.sqrt(disc)) / 2.0
        self.current = self.i_elec + p / max(self.V_term, 1e-6)
