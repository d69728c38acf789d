"""The seed paper's published results (Grazioso et al. 2023), the targets the runner prints beside its own.

Keys follow the paper's quantities: BV bounce velocity (m/s), BA bounce
acceleration (m/s^2), AV pitch angular velocity (deg/s), AA pitch angular
acceleration (deg/s^2), VA vertical acceleration (m/s^2), LA longitudinal
acceleration (m/s^2).  Values are (locked, unlocked).
"""

QUANTITY_NAMES = {
    "BV": "bounce_velocity", "BA": "bounce_acceleration", "AV": "pitch_velocity",
    "AA": "pitch_acceleration", "VA": "vertical_acceleration", "LA": "longitudinal_acceleration",
}
UNITS = {"BV": "m/s", "BA": "m/s^2", "AV": "deg/s", "AA": "deg/s^2", "VA": "m/s^2", "LA": "m/s^2"}

PAPER = {
    "bump": {"table": "Table V", "speed": 0.55,
             "p2p": {"BV": (0.41, 0.40), "BA": (35.81, 21.30), "AV": (91.79, 93.54), "AA": (7.27e3, 2.52e3)},
             "rms": {"BV": (5.07e-2, 4.66e-2), "BA": (2.67, 1.36), "AV": (11.22, 10.94), "AA": (385.73, 211.80)}},
    "ditch": {"table": "Table VI", "speed": 0.1,
              "p2p": {"VA": (9.040, 4.055), "LA": (14.690, 7.830)},
              "rms": {"VA": (0.799, 0.559), "LA": (1.137, 0.772)}},
    "step": {"table": "Table VII", "speed": 0.5,
             "p2p": {"VA": (11.074, 8.294)}, "rms": {"VA": (2.600, 1.756)}},
    "iso": {"table": "Table VIII", "speed": 0.5,
            "p2p": {"VA": (35.901, 30.166)}, "rms": {"VA": (3.753, 2.609)}},
    # Section 3.2.1 / Fig. 9: vertical acceleration RMS, measured / simulated (suspension in operation)
    "strips_0.1": {"table": "Fig. 9", "speed": 0.1, "field_rms_VA": 0.052, "sim_rms_VA": 0.049},
    "strips_0.2": {"table": "Fig. 9", "speed": 0.2, "field_rms_VA": 0.103, "sim_rms_VA": 0.100},
    "bump_0.25": {"table": "Fig. 16", "speed": 0.25},
}


def ratio_quantity(scenario: str) -> str:
    """The quantity whose unlocked/locked RMS ratio the paper's text quotes: bounce acceleration for the bump,
    vertical acceleration for the others."""
    return "BA" if "BA" in PAPER.get(scenario, {}).get("rms", {}) else "VA"


def paper_ratio(scenario: str, quantity: str = "VA") -> float | None:
    """Unlocked / locked RMS ratio published for a challenging scenario."""
    p = PAPER.get(scenario)
    if not p or "rms" not in p:
        return None
    q = quantity if quantity in p["rms"] else ("BA" if "BA" in p["rms"] else None)
    if q is None:
        return None
    lo, un = p["rms"][q]
    return un / lo
