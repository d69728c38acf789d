"""Ground laws: what the belts stand on, behind one contract (issue 22).

A :class:`GroundLaw` is made once per Twin (:func:`make_ground_law`).  Each control period the Twin calls
:meth:`GroundLaw.begin_period` (a law that works per period, as the Coulomb pads, sets MuJoCo's friction here);
before each physics step it hands a per-step law a :class:`~.contracts.BeltInput` and writes the
:class:`~.contracts.GroundForces` it returns into ``xfrc_applied``, beside the effects' wrench.  A law may run a
whole control period natively (:meth:`GroundLaw.run_period`, the C build of the shear law) when that gives the
same forces as stepping :meth:`GroundLaw.forces` (held together by test/physics/test_track_shear.py).

The laws:

- :class:`FirmShear` (``track_ground.model: 1``, the default): MuJoCo's normal contacts under the belt and the
  Janosi-Hanamoto shear law of :mod:`.track` (numpy and C back ends).
- :class:`~.coulomb_pads.CoulombPads` (``track_ground.model: 0``): MuJoCo's own friction on the pads, mu set once
  per control period from the paper's modified Coulomb law.  Kept, behind the same contract, because the paper's
  static tests hold the robot on plates by contact friction and it is the cost baseline of ``bench/rtf.py``; it
  is ill-posed on pivots (it does not converge with the step), which is why it is not the default.
- a deformable soil (issue 22) is the next implementation; its closed forms and named soils are in
  :mod:`.terramechanics`.

Effects change a law through :class:`~.contracts.GroundModifiers`, which each law maps onto its own parameters.
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..model.contact import track_model
from .contracts import BeltInput, EffectAction, GroundForces, GroundModifiers


_NO_ACTION = EffectAction()  # a law that changes nothing of a period (shared; the records are frozen)


class GroundLaw:
    """The contract.  ``traction`` (2,) holds the ground's force along each belt after the last update."""

    name: ClassVar[str] = ""
    per_step: ClassVar[bool] = True  # forces before every physics step (True), or MuJoCo's own friction (False)

    def __init__(self, model, data, info, cfg, modifiers: GroundModifiers = GroundModifiers()):
        self.model, self.data, self.info, self.cfg, self.modifiers = model, data, info, cfg, modifiers
        self.traction = np.zeros(2)
        self.bodies = np.array([int(info.hull_body)])

    def reset(self) -> None:
        self.traction[:] = 0.0

    def begin_period(self, view, voltage: bool, belt_scale: np.ndarray) -> EffectAction:
        """Once per control period, before its physics steps; returns the law's own change of the period (belt
        scale, hull wrench), if any."""
        return _NO_ACTION

    def forces(self, inp: BeltInput) -> GroundForces:
        raise NotImplementedError

    def run_period(self, n_sub: int, voltage: bool, belt_scale: np.ndarray, r: float, dof: np.ndarray,
                   base_wrench: np.ndarray) -> bool:
        """Run the whole control period natively (forces, mj_step x n_sub) and return True, or return False."""
        return False

    def traction_now(self, voltage: bool) -> np.ndarray:
        return self.traction.copy()


LATERAL_FACTOR = (0.1, 3.0)  # the shear law's range of track_ground.lateral_mu_factor (track.shear_params)


def shear_config(cfg, mods: GroundModifiers, mu_ref: float | None = None):
    """The config with the modifiers mapped onto the shear law's parameters (the firm shear and the soil's
    shear share them).

    slip_k: Wong-Chiang's straight-line slip at small traction is i = (2 K / (mu l)) F_x / (W/2), so a slip k per
    traction ratio adds k mu_s l / 2 to K.  lateral_mu_add: mu_t adds to the coefficient across the belt, the
    lateral factor grows by mu_t / mu_ref, mu_ref the ground's strength per unit load (firm: mu_s; a soil:
    tan(phi) + c / p0), held in the shear law's range (a skid resistance of more than twice a weak soil's whole
    strength is held there; on firm ground mu_t <= 0.5 never reaches it)."""
    if mods.is_off:
        return cfg
    from ..model.templates import wheelbase
    new = cfg.copy()
    if mods.slip_k:
        dK = mods.slip_k * cfg["contact.mu_static"] * wheelbase(cfg) / 2
        new.set("track_ground.shear_modulus_K", cfg["track_ground.shear_modulus_K"] + dK, source="effect track_slip")
    if mods.lateral_mu_add:
        mu = cfg["contact.mu_static"] if mu_ref is None else mu_ref
        f = cfg["track_ground.lateral_mu_factor"] + mods.lateral_mu_add / max(mu, 1e-9)
        new.set("track_ground.lateral_mu_factor", min(max(f, LATERAL_FACTOR[0]), LATERAL_FACTOR[1]),
                source="effect skid_resistance")
    return new


class FirmShear(GroundLaw):
    """Firm ground: MuJoCo's normal contacts (condim 1) and the Janosi-Hanamoto shear law (:mod:`.track`)."""

    name = "janosi"

    def __init__(self, model, data, info, cfg, modifiers: GroundModifiers = GroundModifiers(), sides=("left", "right")):
        super().__init__(model, data, info, cfg, modifiers)
        from .track import ShearTrack
        self.track = ShearTrack(model, data, info, shear_config(cfg, modifiers), sides)
        self.traction = self.track.traction  # one array: the track's
        self.hull = int(info.hull_body)

    def reset(self) -> None:
        self.track.reset()

    def forces(self, inp: BeltInput) -> GroundForces:
        tr = self.track
        if tr.c is not None:  # the C update writes the hull's xfrc_applied: with a zero base that is the wrench
            tr.xfrc_base[:] = 0.0
            tr.c.update(inp.dt, inp.belt_speed)
            wrench = inp.data.xfrc_applied[self.hull].copy()
        else:
            tr.update(inp.dt, inp.belt_speed)
            wrench = tr.wrench.copy()
        return GroundForces(tr.traction.copy(), self.bodies, wrench[None, :])

    def run_period(self, n_sub, voltage, belt_scale, r, dof, base_wrench) -> bool:
        return c_period(self.track, n_sub, voltage, belt_scale, r, dof, base_wrench)


def c_period(track, n_sub, voltage, belt_scale, r, dof, base_wrench) -> bool:
    """A shear track's control period in its C build, the effects' wrench on the hull as the base; False where it
    has none (the numpy path then steps)."""
    if track.c is None:
        return False
    track.xfrc_base[:] = base_wrench
    track.c.period(n_sub, voltage, belt_scale, r, dof)
    return True


def make_ground_law(model, data, info, cfg, modifiers: GroundModifiers = GroundModifiers(),
                    sides=("left", "right"), soil=None, terrain=None) -> GroundLaw:
    """The law the config (``track_ground.model``) and *soil* (a :class:`~.terramechanics.Soil`, or None for
    firm ground) select; *terrain* gives the soil its surface."""
    if soil is not None:
        from .soil import SoilLaw
        return SoilLaw(model, data, info, cfg, soil, modifiers, sides, terrain)
    if track_model(cfg) == "janosi":
        return FirmShear(model, data, info, cfg, modifiers, sides)
    from .coulomb_pads import CoulombPads
    return CoulombPads(model, data, info, cfg, modifiers, sides)
