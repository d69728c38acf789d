"""ISO 8608 random road profiles (harmonic superposition).

Displacement PSD G_d(n) = G_d(n0) (n / n0)^-w, n0 = 0.1 cycles/m, waviness
w = 2.  Class centres G_d(n0), 1e-6 m^3: A 16, B 64, C 256, D 1024, E 4096,
F 16384, G 65536, H 262144 (each class x4).  Synthesis over the band
[n1, n2] in bins of width n1 from n1 up (the last one cut at n2; 16 equal bins
where the band is narrower than 16 n1), each at its centre frequency n_i:

    h(x) = sum_i sqrt(2 G_d(n_i) dn) cos(2 pi n_i x + phi_i),  phi_i ~ U(0, 2 pi)

Its theoretical variance is the PSD integrated over the band,
sigma^2 = G_d(n0) n0^2 (1/n1 - 1/n2) for w = 2.  The paper's class F profile
(RMS 0.0383 m) fits the band n1 = 0.1 cycles/m (a 10 m profile) up to
n2 = 4 cycles/m (0.25 m wavelength; shorter waves are below the belt's
pads), for which sigma = 0.0400 m.  Each frequency bin's amplitude carries the
exact integral of the PSD over the bin.  The phases are drawn in bin order from
one seeded generator, so two profiles of one seed and n1 whose tops both end on
a whole bin share every wave below the lower top: raising the top adds only
shorter waves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import TerrainError

N0 = 0.1  # cycles/m, ISO 8608 reference spatial frequency
ISO_CLASSES = {c: 16e-6 * 4 ** i for i, c in enumerate("ABCDEFGH")}


@dataclass
class IsoProfile:
    x: np.ndarray
    h: np.ndarray
    iso_class: str
    gd_n0: float
    band: tuple[float, float]
    seed: int
    rms_theory: float

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean((self.h - self.h.mean()) ** 2)))


@dataclass(frozen=True)
class IsoWaves:
    """The profile's waves: h(x) = sum_i amp_i cos(2 pi n_i x + phi_i), a closed form of x (period 2 / n1 when the
    bins are n1 wide).  ``var`` is the band integral of the PSD (the sum's variance)."""
    n: np.ndarray
    amp: np.ndarray
    phi: np.ndarray
    iso_class: str
    gd_n0: float
    band: tuple[float, float]
    var: float

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return (self.amp * np.cos(2.0 * np.pi * self.n * x[..., None] + self.phi)).sum(axis=-1)


def iso_waves(iso_class: str = "F", length: float = 10.0, dx: float = 0.01, seed: int = 0,
              band: tuple[float, float] | None = None, waviness: float = 2.0) -> IsoWaves:
    """The waves of :func:`iso_profile` (same arguments, same checks, the same draws from *seed*)."""
    cls = str(iso_class).upper()
    if cls not in ISO_CLASSES:
        raise TerrainError(f"ISO 8608 class '{iso_class}' is unknown; expected one of A..H")
    if not (0.5 <= length <= 1000.0):
        raise TerrainError(f"ISO profile length {length!r} m is out of range; allowed 0.5 .. 1000 m")
    if not (0.001 <= dx <= 0.1):
        raise TerrainError(f"ISO profile step dx {dx!r} m is out of range; allowed 0.001 .. 0.1 m")
    n1, n2 = band if band is not None else (1.0 / length, 10.0)
    if not (0 < n1 < n2 <= 0.5 / dx):
        raise TerrainError(f"ISO band [{n1}, {n2}] cycles/m is invalid; need 0 < n1 < n2 <= {0.5 / dx:g} (Nyquist)")
    gd0 = ISO_CLASSES[cls]
    rng = np.random.default_rng(seed)
    # bins of width n1 (the profile's own frequency resolution) from n1 up, the last one cut at n2 (16 equal bins
    # where the band is narrower); each bin's amplitude carries the exact integral of the PSD over the bin, so the
    # sum's variance equals the band integral
    n_whole = (n2 - n1) / n1
    if n_whole >= 16:
        n_freq = int(math.ceil(n_whole - 1e-6))
        edges = n1 + n1 * np.arange(n_freq + 1)  # every inner edge is below n2 (n_freq <= n_whole + 1)
        edges[-1] = n2
    else:
        n_freq = 16
        edges = np.linspace(n1, n2, n_freq + 1)
    n = 0.5 * (edges[:-1] + edges[1:])
    if abs(waviness - 1.0) < 1e-12:
        band_int = gd0 * N0 * np.log(edges[1:] / edges[:-1])
    else:
        band_int = gd0 * N0 ** waviness * (edges[:-1] ** (1 - waviness) - edges[1:] ** (1 - waviness)) / (waviness - 1)
    amp = np.sqrt(2.0 * band_int)
    phi = rng.uniform(0.0, 2.0 * np.pi, n_freq)
    return IsoWaves(n, amp, phi, cls, gd0, (float(n1), float(n2)), float(np.sum(band_int)))


def iso_profile(iso_class: str = "F", length: float = 10.0, dx: float = 0.01, seed: int = 0,
                band: tuple[float, float] | None = None, waviness: float = 2.0) -> IsoProfile:
    """A seeded ISO 8608 profile of *length* metres sampled every *dx* metres."""
    w = iso_waves(iso_class, length, dx, seed, band, waviness)
    x = np.arange(0.0, length + 0.5 * dx, dx)
    h = (w.amp[None, :] * np.cos(2.0 * np.pi * w.n[None, :] * x[:, None] + w.phi[None, :])).sum(axis=1)
    return IsoProfile(x, h, w.iso_class, w.gd_n0, w.band, int(seed), float(np.sqrt(w.var)))
