"""Field-run validation of the twin: the paper's metrics (Section 3.2, Eqs. 11-14) and an HTML report.

``metrics`` is pure numpy; ``report`` (matplotlib) is imported on demand.
"""
from .metrics import (PHASES, error_by_phase, final_error_E, geodetic_to_enu, heading_error_Epsi,
                      manoeuvre_phases, path_length, position_error_Ep, rms, torque_from_battery,
                      torque_rms_error, worst_windows, wrap_angle, yaw_from_quat)

__all__ = ["PHASES", "error_by_phase", "final_error_E", "geodetic_to_enu", "heading_error_Epsi",
           "manoeuvre_phases", "path_length", "position_error_Ep", "rms", "torque_from_battery",
           "torque_rms_error", "worst_windows", "wrap_angle", "yaw_from_quat"]
