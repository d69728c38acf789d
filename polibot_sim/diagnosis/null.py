"""The diagnosis' null: bags the nominal model would record of itself (a parametric bootstrap).

A copy keeps the bag's own inputs (its encoder readings, its IMU gyro, hence its manoeuvre phases) and
replaces what the sensors read with the nominal model's own motion, integrated under small numerical
perturbations (a time step 0.8x or 0.5x the model's, the encoder angles re-quantised by a uniform
offset of up to one count, the initial heading moved by the noise of the heading the replay starts at: the
IMU's orientation noise over the root of the standstill samples it is the mean of), plus freshly
drawn sensor noise (config ``sensors``).  The copies behind the fitted parameters' intervals (*stratified*,
:meth:`.search.Search.null_vecs_at`) move the initial heading by +-1 sigma of that noise, the sign set by
the copy's index (:func:`start_offset`), not a draw: the start heading's noise turns the whole path, so with
six copies a drawn offset made most of the spread of a fitted heading bias hang on six numbers (coverage case
2, when the replay started at one IMU sample: the copies' standard error 0.12 deg, its estimate's spread over
12 noise seeds 0.30; ``bench/interval_spread.py``).  The nominal model's copies behind the tests keep the
draw: made stratified, a nominal bag's null for a grade moved from 0.62 to 0.044 (a false discovery,
``test_no_false_discovery_on_bags_of_the_nominal_model[other_seed]``), which says that six copies pin that
null poorly; not settled (notes of 2026-12-24, evening).  Validated against the model's baseline simulation, a copy's
residuals are what a correct model leaves: sensor noise, quantisation and numerics, correlated in time
as the real ones are.  The diagnosis projects them on each effect's sensitivities to get the null
distribution of the effect's improvement (:mod:`polibot_sim.diagnosis.stepwise`).
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

from ..common import G
from ..validation.replay_sim import SimTrace, initial_state, simulate_bag

STEP_FACTORS = (0.8, 0.5)  # the copies' time steps, in turn, as a fraction of the model's


START_SIGNS = (1.0, 1.0, -1.0, -1.0, 1.0, -1.0)  # the copies' initial-heading offsets, in turn (start_offset)


def start_offset(index: int) -> float:
    """The initial-heading offset of copy *index*, in sigmas of the IMU's orientation noise: +1 or -1, so
    that every set of copies has exactly that noise's variance, and six of them (the default) sum to zero,
    each time step (STEP_FACTORS, alternating by index) meeting both signs."""
    return START_SIGNS[index % len(START_SIGNS)]


def start_heading_sigma(fd, cfg) -> float:
    """The noise (rad) of the heading a replay of *fd* starts at: the IMU's orientation noise over the square
    root of the number of standstill samples :func:`~polibot_sim.validation.replay_sim.initial_state` averages
    (white noise, as the IMU model's)."""
    _, n = initial_state(fd, float(fd.gps.t[0]))
    return float(cfg["sensors.imu_orientation_noise"]) / np.sqrt(n)


def perturbed_inputs(fd, cfg, rng, index: int = 0, stratified: bool = False) -> object:
    """The bag with its encoder angles re-quantised (a uniform offset within one count per sprocket) and
    its orientations turned by a heading offset drawn from the IMU's orientation noise (*stratified*: the
    offset of copy *index*, :func:`start_offset` sigmas; the draw is made either way, so that the noise drawn
    after it is the same): the inputs a nominal robot could have produced the same readings from."""
    out = copy.copy(fd)
    n_counts = float(cfg["sensors.encoder_counts_per_rev"]) * float(cfg["drive.gear_ratio"])
    q = 2.0 * np.pi / n_counts
    out.joints = dataclasses.replace(fd.joints, position=fd.joints.position + rng.uniform(0.0, q, size=2))
    sigma = start_heading_sigma(fd, cfg)
    d = rng.normal(0.0, sigma)
    if stratified:
        d = start_offset(index) * sigma
    rot = Rotation.from_euler("z", d)
    quat = fd.imu.quat.copy()
    ok = np.isfinite(quat).all(axis=1)
    quat[ok] = (rot * Rotation.from_quat(quat[ok], scalar_first=True)).as_quat(scalar_first=True)
    out.imu = dataclasses.replace(fd.imu, quat=quat)
    return out


def copy_of(fd, trace: SimTrace, cfg, rng):
    """A bag of the model's motion *trace* read by the bag's sensors at the bag's sample times, with fresh
    noise: GNSS (horizontal and vertical), IMU orientation and acceleration, battery current."""
    out = copy.copy(fd)
    t0 = trace.t[0]
    tg = fd.gps.t
    sig_h, sig_v = float(cfg["sensors.gps_horizontal_noise"]), float(cfg["sensors.gps_vertical_noise"])
    e = np.interp(tg, trace.t, trace.gps[:, 0]) + rng.normal(0.0, sig_h, len(tg))
    n = np.interp(tg, trace.t, trace.gps[:, 1]) + rng.normal(0.0, sig_h, len(tg))
    u = rng.normal(0.0, sig_v, len(tg))
    # the model's first sample is the bag's first fix (the validation's origin); a copy's first fix carries
    # its own noise, as the bag's did
    known = np.isfinite(fd.gps.alt)
    alt0 = float(fd.gps.alt[known][0]) if known.any() else 0.0
    i0 = int(np.clip(np.searchsorted(tg, t0), 0, len(tg) - 1))
    e0, n0 = float(np.interp(tg[i0], trace.t, trace.gps[:, 0])), float(np.interp(tg[i0], trace.t, trace.gps[:, 1]))
    lat, lon, alt = pymap3d.enu2geodetic(e - e0, n - n0, u, float(fd.gps.lat[i0]), float(fd.gps.lon[i0]), alt0,
                                         deg=True)
    out.gps = dataclasses.replace(fd.gps, lat=np.asarray(lat, float), lon=np.asarray(lon, float),
                                  alt=np.where(known, np.asarray(alt, float), np.nan))
    ti = fd.imu.t
    sig_q, sig_a = float(cfg["sensors.imu_orientation_noise"]), float(cfg["sensors.imu_accel_noise"])
    yaw = np.interp(ti, trace.t, trace.yaw) + rng.normal(0.0, sig_q, len(ti))
    att = trace.attitude if trace.attitude is not None else np.zeros((len(trace.t), 2))
    pitch = np.interp(ti, trace.t, att[:, 0]) + rng.normal(0.0, sig_q, len(ti))
    roll = np.interp(ti, trace.t, att[:, 1]) + rng.normal(0.0, sig_q, len(ti))
    quat = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_quat(scalar_first=True)
    quat[~np.isfinite(fd.imu.quat).all(axis=1)] = np.nan  # where the bag had no orientation, nor does the copy
    acc = fd.imu.acc.copy()
    acc[:, 2] = np.interp(ti, trace.t, trace.acc_z) + G + rng.normal(0.0, sig_a, len(ti))
    out.imu = dataclasses.replace(fd.imu, quat=quat, acc=acc)
    if fd.battery is not None and trace.battery is not None:
        tb = fd.battery.t
        cur = np.interp(tb, trace.t, trace.battery[:, 0]) + rng.normal(0.0, float(cfg["sensors.current_noise"]),
                                                                        len(tb))
        out.battery = dataclasses.replace(fd.battery, current=np.where(np.isfinite(fd.battery.current), cur, np.nan),
                                          voltage=np.interp(tb, trace.t, trace.battery[:, 1]))
    return out


def copy_config(cfg, index: int):
    """The config copy *index* is integrated with: the model's at ``STEP_FACTORS[index % 2]`` times its step."""
    c = cfg.copy()
    c.set("simulation.timestep", float(cfg["simulation.timestep"]) * STEP_FACTORS[index % len(STEP_FACTORS)],
          source="diagnosis null copy: numerical perturbation")
    return c


def null_copy(args) -> object:
    """One copy (see the module doc); *args* = (fd, cfg, effects, terrain, name, index, seed[, stratified]),
    picklable for a process pool.  Copy *index* is integrated at ``STEP_FACTORS[index % 2]`` times the model's
    step; *stratified* (default False): its initial-heading offset is :func:`start_offset`'s."""
    fd, cfg, effects, terrain, name, index, seed = args[:7]
    stratified = bool(args[7]) if len(args) > 7 else False
    rng = np.random.default_rng([seed, index])
    trace = simulate_bag(perturbed_inputs(fd, cfg, rng, index, stratified), copy_config(cfg, index), effects,
                         terrain=terrain, name=name)
    return copy_of(fd, trace, cfg, rng)
