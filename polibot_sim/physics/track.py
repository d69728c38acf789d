"""Track-ground shear: the Janosi-Hanamoto law over MuJoCo's normal contacts (issue 10).

MuJoCo gives the belt geoms' normal contacts (``condim=1``); the tangential force is ours: sample points along
each belt carry a shear displacement (Wong and Chiang's integral of the slip velocity), whose Janosi-Hanamoto
stress, times the modified Coulomb mu(|v_slip|) (:mod:`.friction`), acts on the hull at the ground point.
Quantities read after one physics step are applied during the next.  The argument (load sharing, unloading,
Kelvin-Voigt lead, shear limit): docs/design.md, "physics.track".
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from ..common import G
from ..errors import ConfigError
from ..model.contact import MODELS, track_model  # noqa: F401  (the choice is the model's; re-exported)
from .friction import coulomb_mu

def shear_params(cfg) -> dict:
    """The law's parameters from the config, checked."""
    p = {"K": cfg["track_ground.shear_modulus_K"], "zeta": cfg["track_ground.shear_damping_ratio"],
         "j_max": cfg["track_ground.shear_limit"], "ds": cfg["track_ground.sample_spacing"],
         "mu_s": cfg["contact.mu_static"], "mu_d": cfg["contact.mu_dynamic"],
         "v_s": cfg["contact.v_stiction"], "v_d": cfg["contact.v_friction"],
         "mu_lat": cfg["track_ground.lateral_mu_factor"], "tau_r": cfg["track_ground.unload_relaxation"],
         "N_r": cfg["track_ground.unload_load"]}
    for k, lo, hi in (("K", 1e-4, 0.5), ("zeta", 0.0, 5.0), ("j_max", 2.0, 50.0), ("ds", 0.005, 0.5),
                      ("mu_lat", 0.1, 3.0), ("tau_r", 1e-4, 1.0), ("N_r", 1e-3, 100.0)):
        if not lo <= p[k] <= hi:
            raise ConfigError(f"track_ground parameter {k} = {p[k]!r} is out of range; allowed {lo:g} .. {hi:g}")
    # Kelvin-Voigt lead: damping ratio zeta of the stick mode omega = sqrt(mu_s g / K) of the robot on its springs
    p["tau_d"] = 2.0 * p["zeta"] / math.sqrt(p["mu_s"] * G / p["K"])
    return p


class ShearTrack:
    """Sample points, their shear state and the per-step force update for one Twin."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, info, cfg, sides=("left", "right"),
                 order=("front_run", "front_pad0", "front_pad1", "middle_front_pad0", "middle_rear_pad0",
                        "rear_pad0", "rear_run")):
        self.p = shear_params(cfg)
        m = model
        self.m, self.d = m, data
        ds = self.p["ds"]
        geoms, gsign, pt_geom, pt_u, pt_s, pt_side, start, count = [], [], [], [], [], [], [], []
        for si, s in enumerate(sides):
            for name in order:
                g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_{name}")
                if g < 0:
                    raise ConfigError(f"belt geom '{s}_{name}' is missing from the model")
                h = float(m.geom_size[g, 1])  # capsule half length along its z axis
                n = max(2, int(math.ceil(2 * h / ds)) + 1)
                sg = info.belt_axes_sign[g]  # local z * sg = the belt's direction of motion (forward drive)
                u = np.linspace(-h, h, n) * sg  # ordered along the belt's flow
                k = len(geoms)
                geoms.append(g)
                gsign.append(sg)
                start.append(len(pt_u))
                count.append(n)
                pt_geom += [k] * n
                pt_u += u.tolist()
                pt_s += np.linspace(0.0, 1.0, n).tolist()
                pt_side += [si] * n
        self.geoms = np.array(geoms)
        self.n_geom = len(geoms)
        self.gsign = np.array(gsign, dtype=float)
        self.start = np.array(start)
        self.count = np.array(count)
        self.pt_geom = np.array(pt_geom)
        self.pt_u = np.array(pt_u)  # local z coordinate of each point on its geom's axis
        self.pt_side = np.array(pt_side)
        self.pt_s = np.array(pt_s)  # place along the geom's points in flow order, 0 .. 1
        self.pt_gid = self.geoms[self.pt_geom]
        self.pt_radius = m.geom_size[self.pt_gid, 0].copy()
        bodies = m.geom_bodyid[self.pt_gid]
        # the belt point moves with the body that carries the road wheel's axle (a pad's parent), plus the belt
        # speed: a pad's rocking about the axle stands for the belt wrapping the wheel, not for the belt sliding
        is_pad = np.array(["_pad" in mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in self.pt_gid])
        self.pt_vbody = np.where(is_pad, m.body_parentid[bodies], bodies)
        # The shear force acts at the ground point, on the hull: along the belt it reaches the hull through
        # the belt's tension and the sprocket (the road wheels roll freely on the belt and pass no
        # longitudinal force to their arms); across it, through the wheels' guides and the arms' hinges,
        # which are rigid in that direction.  So no pad is pitched and no arm is jacked by it.
        self.hull = int(info.hull_body)
        self.pt_root = m.body_rootid[bodies]
        self.n = len(pt_u)
        self.geom_to_k = -np.ones(m.ngeom, dtype=int)
        self.geom_to_k[self.geoms] = np.arange(self.n_geom)
        self._neighbours(data)
        self.j = np.zeros((self.n, 3))
        self.belt_speed = np.zeros(len(sides))
        self.traction = np.zeros(len(sides))
        self.force = np.zeros((self.n, 3))
        self.load = np.zeros(self.n)
        self.xfrc_base = np.zeros(6)  # what the C period loop adds to the hull's wrench (the effects')
        self.wrench = np.zeros(6)  # the shear forces' wrench on the hull after the last update
        self.nrm = np.zeros((self.n, 3))
        from .shear_c import CShear, library
        lib = library()
        self.c = CShear(self, lib) if lib is not None else None  # the C build of update(), same law

    def _neighbours(self, data) -> None:
        """Upstream neighbour of each point for either belt direction and the spacing to it (design pose)."""
        m = self.m
        mujoco.mj_kinematics(m, data)
        pos = self._axis_points(data)
        n = self.n
        prev = np.arange(n) - 1
        nxt = np.arange(n) + 1
        side = self.pt_side
        prev_ok = (prev >= 0) & (side[np.clip(prev, 0, n - 1)] == side)
        next_ok = (nxt < n) & (side[np.clip(nxt, 0, n - 1)] == side)
        self.up_fwd = np.where(prev_ok, prev, -1)  # forward belt motion: material comes from the point before
        self.up_rev = np.where(next_ok, nxt, -1)
        d_prev = np.linalg.norm(pos - pos[np.clip(prev, 0, n - 1)], axis=1)
        d_next = np.linalg.norm(pos - pos[np.clip(nxt, 0, n - 1)], axis=1)
        self.ds_fwd = np.where(prev_ok, np.maximum(d_prev, 1e-3), self.p["ds"])
        self.ds_rev = np.where(next_ok, np.maximum(d_next, 1e-3), self.p["ds"])

    def _axis_points(self, d) -> np.ndarray:
        g = self.pt_gid
        return d.geom_xpos[g] + d.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2] * self.pt_u[:, None]

    def reset(self) -> None:
        self.j[:] = 0.0
        self.force[:] = 0.0
        self.load[:] = 0.0
        self.traction[:] = 0.0
        self.wrench[:] = 0.0

    # ------------------------------------------------------------------ the law
    def loads(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal load N and the load-weighted ground normal (unit, pointing into the robot) of each point."""
        m, d = self.m, self.d
        n = d.ncon
        N = np.zeros(self.n)
        nrm = np.zeros((self.n, 3))
        if n == 0:
            return N, nrm
        con = d.contact
        gg = con.geom[:n]
        k1, k2 = self.geom_to_k[gg[:, 0]], self.geom_to_k[gg[:, 1]]
        adr = con.efc_address[:n]
        sel = ((k1 >= 0) | (k2 >= 0)) & (adr >= 0)
        if not sel.any():
            return N, nrm
        k = np.where(k2 >= 0, k2, k1)[sel]
        sgn = np.where(k2 >= 0, 1.0, -1.0)[sel]  # contact normal points from geom1 to geom2
        fn = d.efc_force[adr[sel]]
        normal = con.frame[:n, 0:3][sel] * sgn[:, None]
        g = self.geoms[k]
        axis = d.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2]
        h = m.geom_size[g, 1]
        z = np.einsum("ij,ij->i", con.pos[:n][sel] - d.geom_xpos[g], axis)
        # the contact's place along the geom's flow-ordered points, 0 (first) .. 1 (last)
        sc = np.clip((z * self.gsign[k] + h) / (2 * h), 0.0, 1.0)
        fn = np.maximum(fn, 0.0)
        ng = self.n_geom
        F = np.bincount(k, fn, ng)
        M = np.bincount(k, fn * sc, ng)
        gn = np.stack([np.bincount(k, normal[:, c] * fn, ng) for c in range(3)], axis=1)
        N[:], nrm[:] = self._spread(F, M, gn)
        return N, nrm

    def _spread(self, F, M, gn):
        """Each geom's load over its points: the linear distribution with the contacts' resultant F and centre
        (M / F), clipped at zero and renormalised (a rigid pad on the ground; for two points, the hat functions)."""
        k = self.pt_geom
        n = self.count[k].astype(float)
        si = self.pt_s
        sbar = np.where(F > 0, M / np.where(F > 0, F, 1.0), 0.5)[k]
        s2 = n * (n + 1) / (12 * (n - 1))
        w = np.maximum(0.0, 1.0 / n + (sbar - 0.5) * (si - 0.5) / s2)
        wsum = np.bincount(k, w, self.n_geom)[k]
        N = F[k] * w / wsum
        gl = np.linalg.norm(gn, axis=1)
        nrm = (gn / np.where(gl > 0, gl, 1.0)[:, None])[k]
        return N, nrm

    def step_update(self, dt: float, belt_speed) -> None:
        """update(), by the C build where there is one."""
        if self.c is not None:
            self.c.update(dt, belt_speed)
        else:
            self.update(dt, belt_speed)

    def update(self, dt: float, belt_speed: np.ndarray) -> None:
        """Advance the shear state by dt from the data's current state; the forces in ``force``, their traction
        per side in ``traction`` and their wrench on the hull in ``wrench`` (nothing is written into MuJoCo)."""
        p = self.p
        N, nrm = self.loads()
        P, axis, vel, vb = self.slip_kinematics(nrm, belt_speed)
        jn, jdot = self.advance_shear(dt, vel, vb, N, nrm)
        sp = np.linalg.norm(vel, axis=1)
        mu = coulomb_mu(sp, p["mu_s"], p["mu_d"], p["v_s"], p["v_d"])
        self.tangential(jn, jdot, N * mu, N, nrm, axis, P)

    def slip_kinematics(self, nrm, belt_speed):
        """Ground points P (n, 3), belt geom axes, the slip velocity of the belt surface at P in the ground plane,
        and each point's belt speed."""
        d = self.d
        g = self.pt_gid
        xmat = d.geom_xmat[g].reshape(-1, 3, 3)
        axis = xmat[:, :, 2]
        P = d.geom_xpos[g] + axis * self.pt_u[:, None] - nrm * self.pt_radius[:, None]  # ground points
        # velocity of the belt geom's body at P (cvel: [angular, linear] at the root's subtree centre of mass)
        vel = self.body_velocity(P)
        vb = belt_speed[self.pt_side]
        vel += axis * (self.gsign * 1.0)[self.pt_geom][:, None] * vb[:, None]  # the belt surface moves along it
        vel -= np.einsum("ij,ij->i", vel, nrm)[:, None] * nrm  # slip in the ground plane
        return P, axis, vel, vb

    def body_velocity(self, P):
        """Velocity (n, 3) of each point's carrying body (the road wheel's axle body) at the points P."""
        d = self.d
        cv = d.cvel[self.pt_vbody]
        r = P - d.subtree_com[self.pt_root]
        w, v = cv[:, 0:3], cv[:, 3:6]
        return v + np.stack([w[:, 1] * r[:, 2] - w[:, 2] * r[:, 1], w[:, 2] * r[:, 0] - w[:, 0] * r[:, 2],
                             w[:, 0] * r[:, 1] - w[:, 1] * r[:, 0]], axis=1)

    def advance_shear(self, dt, vel, vb, N, nrm, K=None, tau_r=None, rut=None):
        """Wong and Chiang's shear displacement advanced by dt (stored in ``j``); returns it and its rate.  *K*,
        *tau_r*: a shear modulus and an unloaded release time per point (soil zones), else the law's.  *rut*: each
        point's share lying in its rut (soil: SoilLaw._rut_share), with which it takes up the slip and keeps its
        shear as a loaded point does."""
        p = self.p
        fwd = vb >= 0
        up = np.where(fwd, self.up_fwd, self.up_rev)
        dsu = np.where(fwd, self.ds_fwd, self.ds_rev)
        j = self.j
        j_up = np.where((up >= 0)[:, None], j[np.maximum(up, 0)], 0.0)
        # dj/dt = v - a (j - j_up), a = |V_b| / ds, integrated exactly over the step for frozen v and j_up
        # (stable whatever a: two points may nearly coincide where pads meet)
        a = np.abs(vb) / dsu
        phi = np.where(a * dt > 1e-9, -np.expm1(-a * dt) / np.where(a > 0, a, 1.0), dt)
        # a point accumulates shear in proportion to its load up to N_r (an unloaded point in the air none)
        s_n = np.minimum(1.0, N / p["N_r"])
        if rut is not None:  # a point in its rut (on the soil it sheared) as a loaded one
            s_n = np.maximum(s_n, rut)
        src = vel * s_n[:, None]
        jn = j + phi[:, None] * (src - a[:, None] * (j - j_up))
        jdot = (jn - j) / dt
        jn -= np.einsum("ij,ij->i", jn, nrm)[:, None] * nrm
        K = p["K"] if K is None else K
        mag = np.linalg.norm(jn, axis=1)
        lim = p["j_max"] * K
        over = mag > lim
        jn[over] *= ((lim[over] if np.ndim(lim) else lim) / mag[over])[:, None]
        # a point that loses its load recovers its shear (the belt element lifts off): j relaxes at the rate
        # 1/tau_r times how far N is below N_r; continuous in N (no reset at N = 0, whose timing would jump)
        rel = np.maximum(0.0, 1.0 - N / p["N_r"]) if rut is None else 1.0 - s_n
        jn *= np.exp(-dt / (p["tau_r"] if tau_r is None else tau_r) * rel)[:, None]
        self.j[:] = jn
        return jn, jdot

    def tangential(self, jn, jdot, strength, N, nrm, axis, P, K=None, tau_d=None) -> None:
        """The Janosi-Hanamoto forces of the shear state with the given strength per point (N: mu N on firm
        ground, c A + N tan(phi) on soil): ``force``, ``traction`` per side and ``wrench`` on the hull.  *K*,
        *tau_d*: a shear modulus and a Kelvin-Voigt lead per point (soil zones), else the law's."""
        d, p = self.d, self.p
        K = p["K"] if K is None else K
        x = jn + (p["tau_d"] if tau_d is None else tau_d[:, None]) * jdot
        x -= np.einsum("ij,ij->i", x, nrm)[:, None] * nrm
        xm = np.linalg.norm(x, axis=1)
        # (1 - exp(-|x|/K)) / |x|, finite at x = 0 (its limit 1/K)
        small = xm < 1e-12 * K
        gain = np.where(small, 1.0 / K, -np.expm1(-xm / K) / np.where(small, 1.0, xm))
        F = -(strength * gain)[:, None] * x
        t_dir = axis * self.gsign[self.pt_geom][:, None]
        if p["mu_lat"] != 1.0:  # anisotropic: the component across the belt scaled
            lat = np.cross(nrm, t_dir)
            ln2 = np.einsum("ij,ij->i", lat, lat)
            fl = np.einsum("ij,ij->i", F, lat) / np.where(ln2 > 0, ln2, 1.0)
            F += (p["mu_lat"] - 1.0) * fl[:, None] * lat
        F[~(N > 0)] = 0.0
        self.force[:] = F
        self.load[:] = N
        self.nrm[:] = nrm
        # traction along each belt (positive pushes the robot forward): minus the force along the belt's motion
        self.traction[:] = -np.bincount(self.pt_side, np.einsum("ij,ij->i", F, t_dir), len(self.belt_speed))
        # the wrench on the hull about its centre of mass (the caller adds it to xfrc_applied)
        tq = np.cross(P - d.xipos[self.hull], F)
        self.wrench[0:3] = F.sum(axis=0)
        self.wrench[3:6] = tq.sum(axis=0)

    def ground_points(self) -> np.ndarray:
        """Each point's ground point now (world frame, m)."""
        d = self.d
        return self._axis_points(d) - self.nrm * self.pt_radius[:, None]

    def cell_lengths(self) -> np.ndarray:
        """The belt length each point stands for: half the spacing to each neighbour (design pose)."""
        fwd_ok, rev_ok = self.up_fwd >= 0, self.up_rev >= 0
        a = np.where(fwd_ok, self.ds_fwd, np.where(rev_ok, self.ds_rev, self.p["ds"]))
        b = np.where(rev_ok, self.ds_rev, a)
        return (np.where(fwd_ok, a, b) + b) / 2
