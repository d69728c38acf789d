"""The paper's modified Coulomb friction law (Section 3.2.1), written once for the whole package.

mu is mu_s up to the stiction transition speed v_s, mu_d from the friction transition speed v_d on, and
Adams' cubic STEP between (zero slope at both ends).  MuJoCo's cone holds true stiction, so Adams' ramp from
zero at v = 0 is left out (docs/design.md, "physics.friction").  The C shear law (``_shear.c``) carries the same
arithmetic; the tests hold the two together.
"""
from __future__ import annotations

import numpy as np


def coulomb_mu(v_slip, mu_s: float, mu_d: float, v_s: float, v_d: float):
    """Friction coefficient at slip speed ``|v_slip|`` (m/s): scalar in, float out; array in, array out.

    A NaN speed gives NaN.  Requires ``v_d > v_s`` (the config checks it).
    """
    v = np.abs(np.asarray(v_slip, dtype=float))
    u = np.minimum(np.maximum((v - v_s) / (v_d - v_s), 0.0), 1.0)
    out = mu_s + (mu_d - mu_s) * u * u * (3.0 - 2.0 * u)
    return out if out.ndim else float(out)


def friction_law(cfg) -> tuple[float, float, float, float]:
    """``(mu_s, mu_d, v_s, v_d)`` from the config's ``contact`` section, in :func:`coulomb_mu`'s order."""
    return (cfg["contact.mu_static"], cfg["contact.mu_dynamic"], cfg["contact.v_stiction"],
            cfg["contact.v_friction"])
