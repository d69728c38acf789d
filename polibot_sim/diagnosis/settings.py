"""The diagnosis' residual scales, levels and budgets (shared by its modules; :mod:`.diagnose` re-exports them)."""
from __future__ import annotations

import math

SIGMA_P = 0.05  # m: position residual scale (GNSS noise plus model tolerance)
SIGMA_PSI = math.radians(1.0)  # rad
SIGMA_T = 0.05  # N m, summed motor torque
SIGMA_ATT = 0.3  # deg, IMU pitch / roll (the attitude filter's noise, 0.005 rad)
SIGMA_A = 0.1  # m/s^2, vertical acceleration (IMU noise 0.02 plus the unmodelled high-frequency content)
SIG = {"p": SIGMA_P, "psi": SIGMA_PSI, "att": SIGMA_ATT, "T": SIGMA_T, "a": SIGMA_A}
FALLBACKS = 2  # candidates significant by prediction refitted in turn when the best one's fit fails the test
RUNNER_UP = 0.7  # the runner-up is refitted too when it is predicted to remove this share of what the best does
RUNNER_UP_EVALS = 4  # its refit's evaluations (it runs beside the best's; the best's refit takes 2-4)
LINEARITY = 2.0  # a fitted gain off its linear prediction by more than this factor: the prediction is not trusted
BACKWARD_EVALS = 6  # the evaluations of each refit without one kept effect in the final backward elimination
PARSIMONY = 0.02  # fit_effects: a fitted parameter must cut its cost by this fraction to leave its start
NULL_COPIES = 6  # nominal-model copies of each bag behind the null (module polibot_sim.diagnosis.null)
UNEXPLAINED = 1.5  # the best model's residual over the largest of the copies' that is called unexplained
METRIC_KEYS = {"E": "E", "E_p": "E_p", "E_psi": "E_psi_deg", "torque": "torque_rms_error_pct",
               "vertical_acceleration": "vertical_acc_rms_error_pct", "attitude": "attitude_rms_error_deg"}
ALL_METRICS = ("E", "E_p", "E_psi", "torque", "vertical_acceleration", "attitude")
