"""ISO 8608 2-D isotropic ground (polibot_sim.terrain.iso2d): the class's PSD along any line, its RMS.

The field's samples are taken on long parallel lines along x, along y and along the diagonal; the PSD is the mean
Hann-windowed periodogram over the lines, averaged over log-spaced bands of the ISO band and compared with the
class's G_d(n) = G_d(n0) (n / n0)^-2 averaged over the same band.  Tolerance 10 % (issue 23): the realisation's own
spectrum along a line is within 5 % of G_d in these bands (4.2 % at worst over 36 directions and 3 seeds: the
discreteness of 48 directions a stratum; test_each_realisation_s_line_spectrum_is_the_class_s), and the
periodogram's scatter over 96 lines of 410 m is 2-3 % a band (relative standard error 1 / sqrt(bins x lines / 1.5)
for the Hann window's correlated bins, lowest band: 24 bins, if the lines 10.3 m apart were independent), so 10 %
holds the realisation's own error and about two standard errors of the estimate.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from polibot_sim.errors import TerrainError
from polibot_sim.terrain.iso2d import iso_field
from polibot_sim.terrain.iso8608 import ISO_CLASSES, N0, iso_profile
from polibot_sim.terrain.world import make_world

BANDS = 8  # log-spaced analysis bands over [n1, n2] (ratio 1.59 for the default 0.1 .. 4 cycles/m)
LENGTH, STEP, LINES, LINE_SPACING = 409.6, 0.1, 96, 10.3  # m; 5 samples/m: Nyquist 5 cycles/m above the band top 4
DIRECTIONS = {"x": 0.0, "y": math.pi / 2, "diagonal": math.pi / 4}


def _edges(band):
    n1, n2 = band
    return n1 * (n2 / n1) ** (np.arange(BANDS + 1) / BANDS)


def _gd_band_mean(field, a, b):
    """G_d averaged over [a, b]: C (1/a - 1/b) / (b - a), C = G_d(n0) n0^2."""
    return field.gd_n0 * N0 ** 2 * (1 / a - 1 / b) / (b - a)


@pytest.fixture(scope="module")
def world():
    return make_world("iso_f")  # the simulator's terrain:=iso_f: class F, seed 0, band 0.1 .. 4 cycles/m


@pytest.fixture(scope="module")
def periodograms(world):
    """Per direction: frequencies, the mean one-sided PSD over the lines, the samples' std."""
    field = world.height.terms[0]
    s = np.arange(int(round(LENGTH / STEP))) * STEP
    win = np.hanning(s.size)
    out = {}
    for name, ang in DIRECTIONS.items():
        u = np.array([math.cos(ang), math.sin(ang)])
        perp = np.array([-u[1], u[0]])
        origins = 500.0 * u + (np.arange(LINES) * LINE_SPACING)[:, None] * perp
        h = field.lines(origins, u, s)
        h = h - h.mean(axis=1, keepdims=True)
        X = np.fft.rfft(h * win, axis=1)
        psd = (2 * STEP / np.sum(win ** 2)) * np.mean(np.abs(X) ** 2, axis=0)
        out[name] = (np.fft.rfftfreq(s.size, STEP), psd, float(np.sqrt(np.mean(h ** 2))))
    return out


def test_the_lines_are_the_world_s_height(world):
    """The fast line sampler the PSD uses gives World.height's values (the same closed form)."""
    field = world.height.terms[0]
    rng = np.random.default_rng(3)
    o = rng.uniform(-300, 300, (5, 2))
    u = np.array([0.6, -0.8])
    s = np.arange(40) * 0.37
    direct = world.z(o[:, :1] + u[0] * s, o[:, 1:] + u[1] * s)
    assert np.max(np.abs(field.lines(o, u, s) - direct)) < 1e-12


@pytest.mark.parametrize("direction", list(DIRECTIONS))
def test_psd_along_a_line_matches_the_class_gd_over_its_band(world, periodograms, direction):
    field = world.height.terms[0]
    freqs, psd, _ = periodograms[direction]
    edges = _edges(field.band)
    ratios = []
    for a, b in zip(edges[:-1], edges[1:]):
        k = (freqs >= a) & (freqs < b)
        ratios.append(float(psd[k].mean()) / _gd_band_mean(field, a, b))
    print(f"\nPSD / G_d along {direction}, bands {np.round(edges, 3)}: {np.round(ratios, 3)}")
    assert np.all(np.abs(np.array(ratios) - 1) <= 0.10), ratios


@pytest.mark.parametrize("direction", list(DIRECTIONS))
def test_rms_over_the_band_matches_the_closed_form(world, periodograms, direction):
    """sigma^2 = G_d(n0) n0^2 (1/n1 - 1/n2) over the band (40.0 mm for class F, 0.1 .. 4 cycles/m, the 1-D
    profile's closed form); the field's whole RMS adds what a line sees below n1, the strata's summed power."""
    field = world.height.terms[0]
    freqs, psd, rms_all = periodograms[direction]
    n1, n2 = field.band
    k = (freqs >= n1) & (freqs < n2)
    rms_band = math.sqrt(float(np.sum(psd[k])) * (freqs[1] - freqs[0]))
    closed = math.sqrt(field.gd_n0 * N0 ** 2 * (1 / n1 - 1 / n2))
    print(f"\nalong {direction}: band RMS {rms_band * 1e3:.2f} mm (closed form {closed * 1e3:.2f}), whole RMS "
          f"{rms_all * 1e3:.2f} mm (strata {field.rms_theory * 1e3:.2f})")
    assert field.rms_band_theory == pytest.approx(closed, rel=1e-12)
    assert rms_band == pytest.approx(closed, rel=0.05)  # the band variance's estimate: ~1-2 % (its bands summed)
    assert rms_all == pytest.approx(field.rms_theory, rel=0.05)


def test_each_realisation_s_line_spectrum_is_the_class_s():
    """The waves' own 1-D spectrum (each wave's frequency along the line, its power), without any estimator: along
    36 directions, for three seeds, every band holds G_d's power within 5 % (the inverse Abel transform's power,
    sampled by 64 strata of 48 directions)."""
    worst = 0.0
    for seed in range(3):
        field = iso_field("F", seed=seed)
        edges = _edges(field.band)
        want = field.gd_n0 * N0 ** 2 * (1 / edges[:-1] - 1 / edges[1:])
        for ang in np.arange(36) * math.pi / 36:
            fr, pw = field.line_spectrum([math.cos(ang), math.sin(ang)])
            got = np.histogram(fr, edges, weights=pw)[0]
            worst = max(worst, float(np.max(np.abs(got / want - 1))))
    print(f"\nworst band power / G_d - 1 over 36 directions, 3 seeds: {worst:.3f}")
    assert worst < 0.05


@pytest.mark.parametrize("cls", list(ISO_CLASSES))
def test_the_classes_are_the_1d_profile_s(cls):
    """Each class's band RMS is the 1-D profile's of the same class and band (its bins' exact integrals)."""
    f = iso_field(cls, seed=0)
    p = iso_profile(cls, length=10.0, dx=0.01, seed=0, band=f.band)
    assert f.rms_band_theory == pytest.approx(p.rms_theory, rel=1e-9)
    assert f.gd_n0 == ISO_CLASSES[cls]


def test_seeds_are_reproducible_and_distinct():
    a, b, c = iso_field("F", seed=7), iso_field("F", seed=7), iso_field("F", seed=8)
    x = np.linspace(-50, 50, 11)
    assert np.array_equal(a(x, x[::-1]), b(x, x[::-1]))
    assert not np.allclose(a(x, x), c(x, x))


@pytest.mark.parametrize("kw, word", [({"iso_class": "Z"}, "class 'Z'"), ({"band": (4.0, 1.0)}, "band"),
                                      ({"waviness": 9.0}, "waviness")])
def test_bad_parameters_are_one_line(kw, word):
    with pytest.raises(TerrainError, match=word) as e:
        iso_field(**kw)
    assert "\n" not in str(e.value)
