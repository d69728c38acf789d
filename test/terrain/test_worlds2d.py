"""The built-in 2-D worlds (polibot_sim.terrain.worlds2d): left/right-coherent profiles, slopes and cross-slopes,
the 1-D terrains as profiles extruded along y."""
from __future__ import annotations

import math

import numpy as np
import pytest

from polibot_sim.errors import TerrainError
from polibot_sim.physics.core import Twin
from polibot_sim.terrain.iso8608 import iso_profile
from polibot_sim.terrain.world import World, live_ground, make_world, with_start, world_names
from polibot_sim.terrain.worlds2d import CHRONO_COHERENCE, TRACK_GAUGE, coherence


def test_coherent_left_profile_is_the_1d_profile_and_right_keeps_its_psd():
    w = make_world("coherent", iso_class="D", seed=4)
    p = iso_profile("D", length=10.0, dx=0.01, seed=4, band=(0.1, 4.0))
    assert np.allclose(w.z(p.x, TRACK_GAUGE / 2), p.h, rtol=0, atol=1e-12)  # at and beyond the left track
    assert np.allclose(w.z(p.x, 3.0), p.h, rtol=0, atol=1e-12)
    # one period of the waves (at the bins' centres (i + 3/2) n1 from n1 = 0.1 up: 2 / n1 = 20 m) holds each wave
    # in one DFT bin
    x = np.arange(2000) * 0.01
    L, R = np.fft.rfft(w.z(x, 1.0)), np.fft.rfft(w.z(x, -1.0))
    k = np.arange(3, 80, 2)  # bins 2i + 3: the 39 waves at n = (i + 3/2) 0.1 cycles/m, 0.15 .. 3.95
    n = k / 20.0
    assert np.allclose(np.abs(R[k]), np.abs(L[k]), rtol=1e-9)  # the same amplitudes: the class's PSD
    got = np.real(L[k] * np.conj(R[k])) / (np.abs(L[k]) * np.abs(R[k]))
    want = coherence(n, TRACK_GAUGE, *CHRONO_COHERENCE["D"])
    assert np.allclose(got, want, atol=1e-9)
    assert np.allclose(w.z(x, 0.0), 0.5 * (w.z(x, 1.0) + w.z(x, -1.0)), atol=1e-12)  # linear across


def test_coherence_is_one_for_tracks_together_and_falls_with_frequency():
    g = coherence(np.array([0.1, 1.0, 4.0]), TRACK_GAUGE, *CHRONO_COHERENCE["C"])
    assert np.all(np.diff(g) < 0) and 0 < g[-1] < g[0] < 1
    assert coherence(1.0, 1e-9, *CHRONO_COHERENCE["C"]) == pytest.approx(1.0)


def test_a_robot_on_a_slope_and_cross_slope_sits_as_on_flat_ground():
    """Built at the start of a plane rising 6 deg along x and 3 deg along y, facing 0.4 rad: after 1 s at rest the
    hull sits on the plane as on flat ground (its axis within 0.1 deg of its flat-ground tilt from the plane's
    normal, its height along the normal within 2 mm) and it has not slid (< 5 mm)."""
    flat = Twin(terrain=make_world("flat"))
    slope = Twin(terrain=make_world("slope", grade_deg=6.0, cross_deg=3.0, start=(1.0, -2.0, 0.4)))
    normal = np.array([-math.tan(math.radians(6.0)), -math.tan(math.radians(3.0)), 1.0])
    normal /= np.linalg.norm(normal)
    res = []
    for tw, n in ((flat, np.array([0.0, 0.0, 1.0])), (slope, normal)):
        p0 = tw.data.xpos[tw.info.hull_body].copy()
        tw.advance(1.0)
        d = tw.data
        z_axis = d.xmat[tw.info.hull_body].reshape(3, 3)[:, 2]
        p = d.xpos[tw.info.hull_body]
        ground = tw.terrain.height(p[0], p[1])
        res.append((math.degrees(math.acos(min(1.0, float(z_axis @ n)))), (p[2] - ground) * n[2],
                    float(np.linalg.norm(p - p0))))
    (tilt_f, h_f, _), (tilt_s, h_s, moved) = res
    print(f"\nhull tilt from the ground's normal: flat {tilt_f:.3f} deg, slope {tilt_s:.3f} deg; height along "
          f"the normal {h_f * 1e3:.1f} / {h_s * 1e3:.1f} mm; moved {moved * 1e3:.2f} mm")
    assert abs(tilt_s - tilt_f) < 0.1
    assert abs(h_s - h_f) < 2e-3
    assert moved < 5e-3


def test_a_1d_terrain_as_a_world_rides_as_the_1d_terrain():
    """The paper's 10 m ISO profile extruded along y (make_world('profile', terrain='iso')) on the window's lattice
    beside the 1-D terrain's own height field, 6 s at 0.5 m/s: the hull's height follows within 5 mm over its
    94 mm of travel (both fields interpolate the same 0.04 m samples linearly, on lattices offset by 0.01 m), and the
    robot ends within 1 cm of the same place."""
    runs = []
    for ground in ("iso", make_world("profile", terrain="iso", resolution=0.04)):
        tw = Twin(terrain=ground)
        tw.set_sprocket_speed(0.5 / tw.r_s, 0.5 / tw.r_s)
        z = []
        for _ in range(600):
            tw.step()
            z.append(tw.base_pose()[0][2])
        runs.append((np.array(z), tw.base_pose()[0]))
    (z1, p1), (z2, p2) = runs
    print(f"\nhull height: max |1-D - world| {np.abs(z1 - z2).max() * 1e3:.2f} mm over {np.ptp(z1) * 1e3:.1f} mm; "
          f"end {np.linalg.norm(p1[:2] - p2[:2]) * 1e3:.1f} mm apart")
    assert np.abs(z1 - z2).max() < 5e-3
    assert np.linalg.norm(p1[:2] - p2[:2]) < 0.01


def test_names_and_the_simulator_s_ground():
    assert {"flat", "slope", "iso", "coherent", "profile", "iso_f"} <= set(world_names())
    assert isinstance(live_ground("iso_f"), World) and live_ground("iso_f").name == "iso_f"
    assert live_ground("iso") == "iso" and live_ground("bump") == "bump"  # the paper's scenarios keep their own
    w = with_start(make_world("iso_c"), y=12.5)
    assert w.start == (0.0, 12.5, 0.0)


@pytest.mark.parametrize("name, kw, word", [("nowhere", {}, "unknown world"), ("slope", {"grade_deg": 50.0}, "grade"),
                                            ("flat", {"resolution": 0.0}, "resolution"),
                                            ("coherent", {"gauge": -1.0}, "gauge"),
                                            ("iso", {"colour": 1}, "bad parameters")])
def test_bad_world_parameters_are_one_line(name, kw, word):
    with pytest.raises(TerrainError, match=word) as e:
        make_world(name, **kw)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("name", ["flat", "slope", "iso_f", "coherent", "profile"])
def test_world_grid_is_its_height_on_a_meshgrid(name):
    w = make_world(name)
    xs, ys = np.linspace(-3.0, 7.0, 23), np.linspace(-2.0, 2.5, 11)
    assert np.max(np.abs(w.grid(xs, ys) - w.z(*np.meshgrid(xs, ys)))) < 1e-12
