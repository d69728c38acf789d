"""Replay-driven simulation: drive the twin with a field bag's measured sprocket speeds (paper 3.2).

The initial position is the first valid GNSS fix (the origin of the local ENU
frame) and the initial heading comes from the IMU, as in the paper.  The
simulated antenna position, heading, vertical acceleration and motor torque
are recorded every control period and compared with the measurements at the
measured timestamps (:mod:`polibot_sim.validation.validate`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..effects import apply_measurement, simulated_effects
from ..physics.core import Twin
from ..bags.reader import TERRAIN_KEY, TERRAIN_PARAMS_KEY
from ..common import G, pitch_roll_from_quat, rotate_xy, yaw_from_quat
from ..errors import UserError
from .live import SprocketSpeedEstimator


@dataclass
class SimTrace:
    t: np.ndarray  # s, bag time
    gps: np.ndarray  # (N, 2) simulated primary antenna, local ENU (origin = first fix), after measurement effects
    yaw: np.ndarray  # (N,) rad, simulated IMU heading, after measurement effects
    acc_z: np.ndarray  # (N,) m/s^2 IMU specific force z minus g
    torque_motor: np.ndarray  # (N,) summed motor-shaft torque, N m (sprocket torques / gear ratio)
    sprocket_speed: np.ndarray  # (N, 2)
    base: np.ndarray  # (N, 2) base_link ENU
    battery: np.ndarray = None  # (N, 2) simulated battery [current A, voltage V] (the model's /battery)
    wall_s: float = 0.0
    attitude: np.ndarray = None  # (N, 2) IMU pitch, roll (rad)


def terrain_for_bag(name: str) -> tuple[str, dict]:
    """Terrain of a bundled run guessed from its folder name (asphalt and circle: flat hard ground): the last
    resort of :func:`terrain_of`, for bags written before the terrain went into their metadata."""
    n = name.lower()
    if n.startswith("strips"):
        return "strips", {}
    if n.startswith("bump"):
        return "bump", {}
    return "flat", {}


def terrain_of(fd, name: str = "") -> tuple[str, dict, str | None]:
    """(terrain, its parameters, note) of the run in *fd*: the terrain its bag's metadata names (custom_data
    ``polibot_sim.terrain``, written by :class:`~polibot_sim.bags.writer.FieldBagWriter`); for a bag without
    it, the guess from the bag's folder *name* (:func:`terrain_for_bag`), and a note saying so."""
    custom = (getattr(fd, "meta", None) or {}).get("custom") or {}
    terrain = custom.get(TERRAIN_KEY)
    if terrain:
        bag = getattr(fd, "path", None) or name or "bag"  # the bag's path, where there is one
        try:
            params = json.loads(custom.get(TERRAIN_PARAMS_KEY) or "{}")
        except json.JSONDecodeError as err:
            raise UserError(f"{bag}: the metadata's {TERRAIN_PARAMS_KEY} is not JSON ({err})") from None
        if not isinstance(params, dict):
            raise UserError(f"{bag}: the metadata's {TERRAIN_PARAMS_KEY} = {params!r} is not a mapping")
        return str(terrain), check_terrain_params(str(terrain), params, f"{bag}: the metadata's "
                                                  f"{TERRAIN_PARAMS_KEY}"), None
    terrain, params = terrain_for_bag(name)
    return terrain, params, (f"note: the bag's metadata names no terrain ({TERRAIN_KEY}); '{terrain}' is guessed "
                             f"from its folder name '{name}' (pass --terrain to say it)")


def _number(v, what: str, integer: bool = False):
    from ..limits import MAX_TERRAIN_VALUE
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UserError(f"{what} = {v!r} is not a number")
    if isinstance(v, int) and abs(v) > MAX_TERRAIN_VALUE or isinstance(v, float) and not abs(v) <= MAX_TERRAIN_VALUE:
        raise UserError(f"{what} = {v!r} is out of range; expected a finite number of at most {MAX_TERRAIN_VALUE:g} "
                        "in size (polibot_sim.limits.MAX_TERRAIN_VALUE)")
    if integer:
        if isinstance(v, float) and not v.is_integer():
            raise UserError(f"{what} = {v!r} is not a whole number")
        return int(v)
    return float(v)


def check_terrain_params(terrain: str, params: dict, where: str) -> dict:
    """A bag's terrain parameters, checked before a terrain is built from them (issue 26): each parameter of the
    terrain's builder to be of the type of its default, finite and within polibot_sim.limits (grid sizes, strips,
    ISO terms), and no ``mu`` (the ground's friction is the model config's ``contact.mu_static``); one line naming
    the parameter and what was expected otherwise.  Other keys pass (the builders ignore them, as they always
    have).  Returns the parameters, numbers as float or int."""
    import inspect

    from ..limits import MAX_ISO_TERMS, MAX_STRIPS, MAX_TERRAIN_SAMPLES
    from ..terrain.terrains import ISO_DX, ISO_N2, TERRAINS
    key = terrain.lower()
    key = "iso" if key.startswith("iso_") and len(key) == 5 else key
    if key not in TERRAINS:
        return dict(params)  # make_terrain names the unknown terrain
    defaults = {n: p.default for n, p in inspect.signature(TERRAINS[key]).parameters.items()
                if p.kind is p.POSITIONAL_OR_KEYWORD and n != "mu"}
    out = {}
    for k, v in params.items():
        what = f"{where}: {terrain}.{k}"
        if k == "mu":
            raise UserError(f"{what} = {v!r}: mu is not a terrain parameter (the ground's friction is the model "
                            "config's contact.mu_static)")
        if k not in defaults:  # the builders take and ignore other keys (**_), as they always have
            out[k] = v
            continue
        d = defaults[k]
        if isinstance(d, str):
            if not isinstance(v, str) or len(v) > 16:
                raise UserError(f"{what} = {v!r}: expected a short name such as {d!r}")
            out[k] = v
        elif k in ("heights", "band"):
            n_max = MAX_STRIPS if k == "heights" else 2
            if not isinstance(v, list) or not 1 <= len(v) <= n_max or k == "band" and len(v) != 2:
                raise UserError(f"{what}: expected a list of {'2' if k == 'band' else f'1 .. {n_max}'} numbers")
            out[k] = [_number(x, f"{what}[{i}]") for i, x in enumerate(v)]
        else:
            out[k] = _number(v, what, integer=isinstance(d, int) and not isinstance(d, bool))
            if k == "seed" and out[k] < 0:
                raise UserError(f"{what} = {v!r}: expected a seed >= 0")
    if key == "strips" and not 1 <= out.get("n", 24) <= MAX_STRIPS:
        raise UserError(f"{where}: strips.n = {out['n']}: expected 1 .. {MAX_STRIPS} strips "
                        "(polibot_sim.limits.MAX_STRIPS)")
    if key == "bump":
        W, dx = out.get("W", defaults["W"]), out.get("dx", defaults["dx"])
        if dx > 0 and W / dx > MAX_TERRAIN_SAMPLES:
            raise UserError(f"{where}: bump W = {W:g} m at dx = {dx:g} m is {W / dx:.3g} height-field samples, "
                            f"over the limit of {MAX_TERRAIN_SAMPLES} (polibot_sim.limits.MAX_TERRAIN_SAMPLES)")
    if key == "iso":
        length = out.get("length", defaults["length"])
        band = out.get("band") or ([1.0 / length if length > 0 else 1.0, out.get("top_frequency", ISO_N2)])
        dx = out.get("dx") or (min(out.get("max_dx", ISO_DX), 1.0 / (6 * band[1])) if band[1] > 0 else ISO_DX)
        if length > 0 and dx > 0 and band[0] > 0:
            samples = (length + 4.0) / dx
            terms = samples * max(16.0, (band[1] - band[0]) / band[0])
            if samples > MAX_TERRAIN_SAMPLES or terms > MAX_ISO_TERMS:
                raise UserError(f"{where}: iso length {length:g} m at dx {dx:g} m over the band {band[0]:g} .. "
                                f"{band[1]:g} cycles/m is {samples:.3g} samples and {terms:.3g} terms, over the limit "
                                f"of {MAX_TERRAIN_SAMPLES} samples or {MAX_ISO_TERMS} terms (polibot_sim.limits)")
    return out


STANDSTILL_RAD = 1e-3  # rad of either sprocket's angle: the robot stands while neither turns more


def standstill_samples(fd, t0: float) -> np.ndarray:
    """Indices of the IMU samples with an orientation taken while the robot stands as it did at *t0*: within the
    stretch of encoder samples about t0 in which neither sprocket's angle is more than :data:`STANDSTILL_RAD`
    from its angle at t0, from its first sample to its last.  Empty where the robot moves at t0 (fewer than two
    such samples) or the bag has no encoder angles there."""
    jt, jp = fd.joints.t, fd.joints.position
    given = np.isfinite(fd.imu.quat).all(axis=1)
    if len(jt) < 2 or not (jt[0] <= t0 <= jt[-1]):
        return np.zeros(0, dtype=int)
    p0 = np.array([np.interp(t0, jt, jp[:, 0]), np.interp(t0, jt, jp[:, 1])])
    moved = ~(np.abs(jp - p0) <= STANDSTILL_RAD).all(axis=1)  # a NaN angle counts as moved
    before, after = moved & (jt <= t0), moved & (jt > t0)
    lo = jt[np.flatnonzero(before)[-1]] if before.any() else -np.inf
    hi = jt[np.flatnonzero(after)[0]] if after.any() else np.inf
    still = jt[(jt > lo) & (jt < hi)]  # the encoder samples of the standstill: two at least, or none stood
    if len(still) < 2:
        return np.zeros(0, dtype=int)
    return np.flatnonzero(given & (fd.imu.t >= still[0]) & (fd.imu.t <= still[-1]))


def initial_state(fd, t0: float) -> tuple[float, int]:
    """The heading (rad, ENU) the replay starts at, from the IMU, and how many samples it is the mean of.

    While the robot stands at *t0* (:func:`standstill_samples`) its heading does not change, so the start heading
    is the circular mean of every orientation sample of that standstill: one sample's noise would turn the whole
    replayed path (a 0.005 rad error is 5 cm at 10 m).  A robot that moves at t0 starts at the sample nearest
    after t0, as in the paper (n = 1)."""
    still = standstill_samples(fd, t0)
    if len(still) > 1:
        yaw = yaw_from_quat(fd.imu.quat[still])
        return float(np.arctan2(np.mean(np.sin(yaw)), np.mean(np.cos(yaw)))), len(still)
    given = np.flatnonzero(np.isfinite(fd.imu.quat).all(axis=1))  # samples with an orientation
    t, q = fd.imu.t[given], fd.imu.quat[given]
    i = int(np.clip(np.searchsorted(t, t0), 0, len(t) - 1))
    return float(yaw_from_quat(q[i])), 1


def model_readings(effects, t: np.ndarray, gps: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the model's GNSS and IMU read under the measurement effects.  The positions stay referred to
    the first sample, as the measured ones are to the first fix (the validation's origin): an antenna
    lever arm moves the origin with it."""
    _, g = apply_measurement(effects, "gps", t, gps, {"yaw": yaw})
    _, y = apply_measurement(effects, "yaw", t, yaw)
    return g - g[0], y


def _true_start(effects, terrain, terrain_params, yaw0: float) -> tuple[list, float]:
    """The physical effects a run simulates with, and the heading it starts at: the IMU's, or the true one where
    a measurement effect shapes the run on this ground (simulated_effects)."""
    run_effects = simulated_effects(effects, terrain, terrain_params)
    yaw_true = yaw0
    for e in run_effects:
        yaw_true = e.start_yaw(yaw_true)
    return [e for e in run_effects if e.kind == "physical"], yaw_true


def simulate_bag(fd, cfg, effects=(), terrain: str | None = None, terrain_params: dict | None = None,
                 name: str = "", suspension: str = "unlocked", t_start: float | None = None,
                 readings: bool = True) -> SimTrace:
    """Drive the twin with the bag's measured sprocket speeds from the first valid fix to the end.

    The run starts at the heading the IMU reads; a measurement effect that shapes the run on this ground
    (:func:`~polibot_sim.effects.catalog.simulated_effects`: a heading bias on a grade) starts it at the true
    heading instead, and the run comes back rotated about its start into the frame of one started at the IMU's
    heading, so that what the sensors read is formed the same way on every ground.  *readings*: apply the
    measurement effects (False: the run as simulated, in that frame; the diagnosis applies them itself)."""
    import time as _time

    if terrain is None:
        terrain, tp, _ = terrain_of(fd, name)
        terrain_params = {**tp, **(terrain_params or {})}
    t0 = float(fd.gps.t[0]) if t_start is None else float(t_start)
    yaw0, _ = initial_state(fd, t0)
    phys, yaw_true = _true_start(effects, terrain, terrain_params, yaw0)
    wall0 = _time.perf_counter()
    # the model's ground: firm, or the soil its config names (a top-level 'soil:', issue 22)
    tw = Twin(cfg, terrain, suspension, start=(None, yaw_true, None), terrain_params=terrain_params, effects=phys,
              soil=cfg.extra.get("soil"))
    dt = tw.control_period
    # the sprocket speed over each control period comes from the encoder *angles* at its ends, so the
    # simulated sprockets turn exactly as far as the measured ones (velocity samples lag by their window)
    jt = fd.joints.t
    t_end = float(min(jt[-1], fd.gps.t[-1] if fd.gps is not None else jt[-1]))
    n = max(1, int((t_end - t0) / dt))
    G_ = cfg["drive.gear_ratio"]
    T, gps, yaw, accz, tq, om, base = (np.zeros(n + 1), np.zeros((n + 1, 2)), np.zeros(n + 1), np.zeros(n + 1),
                                       np.zeros(n + 1), np.zeros((n + 1, 2)), np.zeros((n + 1, 2)))
    batt = np.full((n + 1, 2), np.nan)
    p_ant0 = tw.sensor("gps_pos")[:2].copy()
    tk_all = t0 + dt * np.arange(n + 1)
    speeds = SprocketSpeedEstimator.period_speeds(jt, fd.joints.position, t0, dt, n)  # the live node's estimator
    torque_every = max(1, int(round(0.1 / dt)))  # torque at 10 Hz (the /battery rate), interpolated between
    # every control period, one row of MuJoCo's sensor data is kept (gps_pos, base_pos, base_quat, imu_acc,
    # sprocket velocities): a single fancy-index per step; positions, heading and acceleration are formed
    # from the rows afterwards, vectorised
    adr = {k: tw.info.sensors[k][0] for k in ("gps_pos", "base_pos", "base_quat", "imu_acc", "imu_quat")}
    pick = np.concatenate([np.arange(adr["gps_pos"], adr["gps_pos"] + 2),
                           np.arange(adr["base_pos"], adr["base_pos"] + 2),
                           np.arange(adr["base_quat"], adr["base_quat"] + 4), [adr["imu_acc"] + 2],
                           np.arange(adr["imu_quat"], adr["imu_quat"] + 4)])
    rows = np.zeros((n + 1, len(pick) + 2))
    sd, qv, dof = tw.data.sensordata, tw.data.qvel, tw._dof
    step, set_speed = tw.step, tw.set_sprocket_speed
    sl, sr = speeds[:, 0].tolist(), speeds[:, 1].tolist()
    for k in range(n + 1):
        if k:
            set_speed(sl[k - 1], sr[k - 1])
            step()
        r = rows[k]
        r[:-2] = sd[pick]
        r[-2:] = qv[dof]
        if k % torque_every == 0:
            tq[k] = float(np.sum(tw.sprocket_torque())) / G_
            tw.electrical()
            batt[k] = (tw.battery.current, tw.battery.V_term)
        else:
            tq[k] = np.nan
    T[:] = tk_all
    gps[:] = rows[:, 0:2] - p_ant0
    base[:] = rows[:, 2:4] - p_ant0
    yaw[:] = yaw_from_quat(rows[:, 4:8])
    accz[:] = rows[:, 8] - G
    att = pitch_roll_from_quat(rows[:, 9:13])
    om[:] = rows[:, 13:15]
    yaw = np.unwrap(yaw)
    if yaw_true != yaw0:  # into the frame of the run started at the IMU's heading (about the start)
        gps, base, yaw = rotate_xy(gps, yaw0 - yaw_true), rotate_xy(base, yaw0 - yaw_true), yaw + (yaw0 - yaw_true)
    ok = np.isfinite(tq)
    tq = np.interp(T, T[ok], tq[ok])
    batt = np.stack([np.interp(T, T[ok], batt[ok, i]) for i in range(2)], axis=1)
    if readings:
        gps, yaw = model_readings(effects, T, gps, yaw)
    return SimTrace(T, gps, yaw, accz, tq, om, base, batt, _time.perf_counter() - wall0, att)
