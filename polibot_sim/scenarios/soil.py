"""Pull against slip on soil (issue 22): the twin on a named soil held back by a towing winch, beside Wong's closed
form.  No ROS here.

:class:`Winch` pays out its cable at a set speed (a spring and damper on the hull's place and speed against the
cable's end), so the robot driving at belt speed V moves at v_tow = (1 - i) V: the slip i is set, the winch's force
is the drawbar pull.  :func:`towed_run` runs one slip; :func:`pull_slip_sweep` the set the scenario summary plots.
Wong's tractive effort is given twice: with the model's own pressure (each loaded belt point's cohesion c A and
friction N tan(phi), developed over K at i x from the front of its track's contact), which the twin must follow,
and for a uniform pressure over 2 b l (the textbook case), which shows what the road wheels' load concentration
changes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import RobotConfig, load_config
from ..effects.catalog import Effect
from ..physics import terramechanics as TM
from ..physics.contracts import EffectAction
from ..physics.core import Twin

SLIPS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6)


class Winch(Effect):
    """A towing winch paying out at *v_tow* along x: force -c (v - v_tow) - k (x - x_cable) on the hull."""
    name = "scenario_winch"
    changes = ("wrench",)

    def __init__(self, v_tow: float, c: float = 3000.0, k: float = 20000.0):
        super().__init__()
        self.v_tow, self.c, self.k = v_tow, c, k
        self.x0 = self.t0 = None
        self.force: list[float] = []

    def control(self, view):
        x, t = view.sensor("base_pos")[0], view.time
        if self.x0 is None:
            self.x0, self.t0 = x, t
        w = np.zeros(6)
        cable = self.x0 + self.v_tow * (t - self.t0)
        w[0] = -self.c * (view.sensor("base_linvel")[0] - self.v_tow) - self.k * (x - cable)
        self.force.append(-w[0])
        return EffectAction(wrench=w)


@dataclass(frozen=True)
class PullSlip:
    """One towed run: the slip it settled to, the belts' traction (tractive effort), the winch's pull (drawbar
    pull), the compaction resistance, and Wong's tractive effort with the model's pressure and with a uniform one
    (N, both tracks)."""
    soil: str
    slip: float
    traction: float
    pull: float
    resistance: float
    wong_own: float
    wong_uniform: float
    rc_uniform: float


def wong_own_pressure(law, slip: float, N=None, P=None) -> float:
    """Wong's tractive effort with the model's own pressure: the sum over loaded belt points of
    (c A_i + N_i tan(phi)) (1 - exp(-i x_i / K)), x_i the distance behind the front of its track's contact: its
    foremost point loaded to the shear law's full contact (unload_load, 1 N; a road wheel's points carry 10-100 N,
    an idler grazing the soil 0.1 N).  *N*, *P*: the points' loads and ground points of one physics step (default:
    the last one's)."""
    tr, s = law.track, law.soil
    N = tr.load if N is None else N
    P = tr.ground_points() if P is None else P
    x = np.zeros(tr.n)
    for side in (0, 1):
        idx = np.flatnonzero((tr.pt_side == side) & (N > 0))
        full = idx[N[idx] >= law.N_ref]
        if len(full):
            x[idx] = np.maximum(P[full, 0].max() - P[idx, 0], 0.0)
    strength = np.where(N > 0, s.c * law.area, 0.0) + N * math.tan(s.phi)
    return float((strength * -np.expm1(-slip * x / s.K)).sum())


def towed_run(slip: float, soil: str = "sandy_loam", cfg: RobotConfig | None = None, V: float = 0.5,
              T: float = 5.0, avg: float = 1.0, patch_length: float = 1.1) -> PullSlip:
    """Drive at belt speed V on flat *soil*, towed back to (1 - slip) V after a 0.5 s settle; means over the last
    *avg* s of *T* (at small slips the shear builds up over a track length and more: 5 s).  *patch_length*: the
    l of the uniform-pressure case (the track's contact length)."""
    cfg = cfg if cfg is not None else load_config()
    winch = Winch(V * (1 - slip))
    tw = Twin(cfg, "flat", soil=soil)
    tw.advance(0.5)
    tw.effects = [winch]  # hooked on after the settle
    tw.set_sprocket_speed(V / tw.r_s, V / tw.r_s)
    law = tw.ground
    tr_sum, vx, R, contact = [], [], [], []
    for _ in range(int(round(T / tw.control_period))):
        tw.step()
        if tw.time > T + 0.5 - avg:
            tr_sum.append(tw.traction.sum())
            vx.append(tw.sensor("base_linvel")[0])
            R.append(law.resistance().sum())
            contact.append((law.track.load.copy(), law.track.ground_points().copy()))
    i = 1.0 - float(np.mean(vx)) / V
    n = len(tr_sum)
    W = float(sum(tw.model.body_mass)) * abs(tw.model.opt.gravity[2])
    b = law.b
    s = law.soil
    z0 = s.static_sinkage(b, TM.uniform_pressure(b, patch_length, W / 2))
    # Wong with the model's pressure over the same steps as the traction: where the contact begins flickers with
    # the loads (one step's front can lie 0.15 m from the next's, and at low slip x from the front is all)
    own = float(np.mean([wong_own_pressure(law, i, N, P) for N, P in contact]))
    return PullSlip(s.name, i, float(np.mean(tr_sum)), float(np.mean(winch.force[-n:])), float(np.mean(R)), own,
                    2 * float(TM.wong_tractive_effort(s, b, patch_length, W / 2, i)),
                    2 * float(s.compaction_resistance(b, z0)))


def pull_slip_sweep(soil: str = "sandy_loam", cfg: RobotConfig | None = None, slips=SLIPS) -> list[PullSlip]:
    return [towed_run(i, soil, cfg) for i in slips]


def pull_slip_table(rows: list[PullSlip]) -> str:
    """Markdown: the twin's traction and pull beside Wong's closed forms."""
    out = [f"### Pull against slip on {rows[0].soil} (twin towed by a winch; Wong's tractive effort)\n",
           "| slip | traction N | pull N | compaction resistance N | Wong, model's pressure N | twin / Wong | "
           "Wong, uniform pressure N | Wong's drawbar pull, uniform N |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.slip:.3f} | {r.traction:.0f} | {r.pull:.0f} | {r.resistance:.1f} | {r.wong_own:.0f} | "
                   f"{r.traction / r.wong_own:.3f} | {r.wong_uniform:.0f} | {r.wong_uniform - r.rc_uniform:.0f} |")
    return "\n".join(out) + "\n"
