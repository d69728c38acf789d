"""ISO 8608 random ground in 2-D: isotropic, with the class's displacement PSD along every line.

The 1-D profile (:mod:`.iso8608`) has G_d(n) = G_d(n0) (n / n0)^-w on its band [n1, n2].  A 2-D isotropic field
seen along any straight line has a 1-D PSD that is the Abel projection of its radial spectrum: a ring of
wavenumbers of radius k and power P spreads its power over the line's frequencies n in [0, k] with density
(2 / pi) / sqrt(k^2 - n^2).  So the radial power density P(k) on [n1, n2] that gives G_d exactly on [n1, n2] along
every line is the inverse Abel transform of G_d truncated at n2 (derivation in :func:`radial_density`):

    P(k) = k [ w C int_0^acosh(n2/k) (k cosh t)^(-w-1) dt  +  C n2^-w / sqrt(n2^2 - k^2) ],   C = G_d(n0) n0^w

(the second term, from the PSD's drop to zero at n2, is the waves that run nearly across the line).  A line also
sees power below n1 (waves of n1 <= k crossing it obliquely), which a 1-D profile does not have: the field's
variance is the band's closed form sigma^2 = C (n1^(1-w) - n2^(1-w)) / (w - 1) plus that part.

Synthesis: a sum of plane waves h = sum_j a_j cos(2 pi k_j . p + phi_j).  The band is cut into log-spaced radial
strata; each stratum holds M waves of equal amplitude carrying the stratum's exact power, at radii spread over the
stratum's power quantiles, in M directions evenly spaced over [0, pi) with a random offset, radii paired with
directions by a random permutation, phases uniform; all drawn from one generator seeded by *seed*, stratum by
stratum.  The field is a closed form of (x, y): deterministic, unbounded, costing memory only for its waves.
:meth:`IsoField.grid` evaluates it on a lattice block in O(rows * cols * waves) through one complex matrix product
(separable plane waves), which is how the physics window fills its tiles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import TerrainError
from ..limits import MAX_ISO2D_WAVES
from .iso8608 import ISO_CLASSES, N0

DEFAULT_BAND = (0.1, 4.0)  # cycles/m: the live 1-D ISO terrain's band (a 10 m profile up to 0.25 m waves)
STRATA = 64  # radial strata over the band (with 48 waves each: the band powers along any line within ~6 % of G_d)
WAVES_PER_STRATUM = 48  # waves per stratum (directions)
_SUB = 256  # sub-points per stratum for the power quantiles


def _reg_density(k: np.ndarray, C: float, w: float, n2: float) -> np.ndarray:
    """The regular part of P(k): k w C int_0^acosh(n2/k) (k cosh t)^(-w-1) dt (Gauss-Legendre, 48 points)."""
    k = np.asarray(k, dtype=float)
    T = np.arccosh(np.clip(n2 / k, 1.0, None))
    u, wt = np.polynomial.legendre.leggauss(48)
    t = 0.5 * T[..., None] * (u + 1.0)
    integ = 0.5 * T * np.sum(wt * np.cosh(t) ** (-w - 1.0), axis=-1)
    return k * w * C * k ** (-w - 1.0) * integ


def radial_density(k, gd_n0: float, band: tuple[float, float], waviness: float = 2.0) -> np.ndarray:
    """P(k), the 2-D field's power per unit radial wavenumber (m^2 per cycle/m), for n1 <= k < n2.

    With G(n) = C n^-w on [n1, n2] and 0 above, the Abel pair G(n) = (2/pi) int_n^n2 P(k) / sqrt(k^2 - n^2) dk,
    P(k) = k f(k), inverts as f(k) = -int_k^inf G'(n) / sqrt(n^2 - k^2) dn; G' is -w C n^(-w-1) on (k, n2) and a
    step of -C n2^-w at n2, whence the two terms (n = k cosh t removes the integrable singularity)."""
    n1, n2 = band
    C = gd_n0 * N0 ** waviness
    k = np.asarray(k, dtype=float)
    return _reg_density(k, C, waviness, n2) + k * C * n2 ** (-waviness) / np.sqrt(np.maximum(n2 * n2 - k * k, 1e-300))


def _stratum_cdf(a: float, b: float, C: float, w: float, n2: float) -> tuple[np.ndarray, np.ndarray]:
    """Sub-point radii over [a, b] and the power below each (the regular part by the trapezoid rule on a grid that
    is uniform in sqrt(n2 - k), so the sqrt behaviour at n2 is resolved; the singular part in closed form)."""
    sa, sb = math.sqrt(n2 - a), math.sqrt(max(n2 - b, 0.0))
    s = np.linspace(sa, sb, _SUB + 1)
    k = n2 - s * s
    reg = _reg_density(k, C, w, n2)
    dk = np.diff(k)
    cum_reg = np.concatenate([[0.0], np.cumsum(0.5 * (reg[1:] + reg[:-1]) * dk)])
    sing = C * n2 ** (-w) * (math.sqrt(max(n2 * n2 - a * a, 0.0)) - np.sqrt(np.maximum(n2 * n2 - k * k, 0.0)))
    return k, cum_reg + sing


_GEMM_MNK = 1 << 17  # products of M N K at most this OpenBLAS runs on the calling thread (dgemm; measured)


def _dot1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b (real, C-contiguous) in blocks small enough that OpenBLAS keeps each on the calling thread."""
    M, K = a.shape
    N = b.shape[1]
    if M * N * K <= _GEMM_MNK:
        return a @ b
    mb, nb = min(M, 64), min(N, 64)
    kb = max(16, _GEMM_MNK // (mb * nb))
    out = np.zeros((M, N))
    for i in range(0, M, mb):
        for j in range(0, N, nb):
            acc = out[i:i + mb, j:j + nb]
            for k in range(0, K, kb):
                acc += a[i:i + mb, k:k + kb] @ b[k:k + kb, j:j + nb]
    return out


def re_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Re(a @ b) for complex a (M, K) and b (K, N), as real products on one thread.  OpenBLAS's threads cost 10 to
    1000 times the work here: on a machine whose cores are busy (2 cores shared by parallel test workers) a
    32 x 3072 x 32 product took 44 ms on two threads against 0.1 ms in single-thread blocks (complex products go
    to threads at smaller sizes still)."""
    ar, ai = np.ascontiguousarray(a.real), np.ascontiguousarray(a.imag)
    br, bi = np.ascontiguousarray(b.real), np.ascontiguousarray(b.imag)
    return _dot1(ar, br) - _dot1(ai, bi)


@dataclass(frozen=True)
class IsoField:
    """A seeded ISO 8608 2-D isotropic field: ``field(x, y)`` (vectorised), ``field.grid(xs, ys)``,
    ``field.block(x0, y0, n, d)``, ``field.lines(origins, direction, s)``."""
    iso_class: str
    gd_n0: float
    band: tuple[float, float]
    seed: int
    waviness: float
    kx: np.ndarray  # cycles/m
    ky: np.ndarray
    amp: np.ndarray  # m
    phase: np.ndarray  # rad
    rms_band_theory: float  # m: sqrt of the PSD integrated over the band (the 1-D profile's closed form)
    rms_theory: float  # m: the field's RMS, band plus the part a line sees below n1 (the strata's powers)
    _steps: dict = field(default_factory=dict, compare=False, repr=False)  # (n, d) -> exp(i 2 pi k j d), j < n

    def __repr__(self) -> str:
        return (f"IsoField(class {self.iso_class}, band {self.band[0]:g}-{self.band[1]:g} cycles/m, seed {self.seed}, "
                f"{self.amp.size} waves)")

    @property
    def coef(self) -> np.ndarray:
        return self.amp * np.exp(1j * self.phase)

    def __call__(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        xf, yf = x.ravel(), y.ravel()
        out = np.empty(xf.shape)
        step = max(1, 2 ** 21 // len(self.amp))
        for i in range(0, len(xf), step):
            ph = np.outer(xf[i:i + step], 2 * np.pi * self.kx)
            ph += np.outer(yf[i:i + step], 2 * np.pi * self.ky)
            ph += self.phase
            out[i:i + step] = np.cos(ph) @ self.amp
        return out.reshape(x.shape)

    def grid(self, xs, ys) -> np.ndarray:
        """The field on the lattice xs x ys: an array (len(ys), len(xs)), rows along y (MuJoCo's height field)."""
        ex = np.exp(1j * 2 * np.pi * np.outer(np.asarray(xs, dtype=float), self.kx))
        ey = np.exp(1j * 2 * np.pi * np.outer(np.asarray(ys, dtype=float), self.ky)) * self.coef
        return re_dot(ey, ex.T)

    def block(self, x0: float, y0: float, n: int, d: float) -> np.ndarray:
        """The field at (x0 + i d, y0 + j d), i, j < n: an array (n, n), rows along y.  The phases of the steps
        j d are computed once per (n, d); a block costs one n x waves x n product."""
        key = (int(n), float(d))
        st = self._steps.get(key)
        if st is None:
            j = np.arange(n) * d
            st = self._steps[key] = (np.ascontiguousarray(np.exp(1j * 2 * np.pi * np.outer(self.kx, j))),
                                     np.exp(1j * 2 * np.pi * np.outer(j, self.ky)))
        c = self.coef * np.exp(1j * 2 * np.pi * (self.kx * x0 + self.ky * y0))
        return re_dot(st[1] * c, st[0])

    def lines(self, origins, direction, s) -> np.ndarray:
        """The field along parallel lines p = origin_r + s u: an array (len(origins), len(s))."""
        o = np.atleast_2d(np.asarray(origins, dtype=float))
        u = np.asarray(direction, dtype=float)
        u = u / np.linalg.norm(u)
        a = np.exp(1j * 2 * np.pi * (o[:, :1] * self.kx + o[:, 1:2] * self.ky)) * self.coef
        b = np.exp(1j * 2 * np.pi * np.outer(np.asarray(s, dtype=float), self.kx * u[0] + self.ky * u[1]))
        return re_dot(a, b.T)

    def line_spectrum(self, direction) -> tuple[np.ndarray, np.ndarray]:
        """The realisation's exact 1-D spectrum along *direction*: each wave's frequency on the line, its power."""
        u = np.asarray(direction, dtype=float)
        u = u / np.linalg.norm(u)
        return np.abs(self.kx * u[0] + self.ky * u[1]), 0.5 * self.amp ** 2


def iso_field(iso_class: str = "F", seed: int = 0, band: tuple[float, float] | None = None, waviness: float = 2.0,
              strata: int = STRATA, waves_per_stratum: int = WAVES_PER_STRATUM) -> IsoField:
    """The seeded 2-D field of an ISO 8608 class over *band* (cycles/m; None: :data:`DEFAULT_BAND`)."""
    cls = str(iso_class).upper()
    if cls not in ISO_CLASSES:
        raise TerrainError(f"ISO 8608 class '{iso_class}' is unknown; expected one of A..H")
    n1, n2 = band if band is not None else DEFAULT_BAND
    if not (0 < n1 < n2 <= 50.0):
        raise TerrainError(f"ISO band [{n1}, {n2}] cycles/m is invalid; need 0 < n1 < n2 <= 50")
    if not (0.5 <= waviness <= 3.5):
        raise TerrainError(f"ISO waviness {waviness!r} is out of range; allowed 0.5 .. 3.5")
    if not (1 <= strata and 4 <= waves_per_stratum and strata * waves_per_stratum <= MAX_ISO2D_WAVES):
        raise TerrainError(f"ISO 2-D synthesis: {strata} strata x {waves_per_stratum} waves; allowed >= 1 x >= 4 and "
                           f"at most {MAX_ISO2D_WAVES} waves (polibot_sim.limits.MAX_ISO2D_WAVES)")
    gd0 = ISO_CLASSES[cls]
    C = gd0 * N0 ** waviness
    rng = np.random.default_rng(seed)
    edges = n1 * (n2 / n1) ** (np.arange(strata + 1) / strata)
    M = int(waves_per_stratum)
    kr, th, amp, power = [], [], [], 0.0
    for j in range(strata):
        k, cum = _stratum_cdf(edges[j], edges[j + 1], C, waviness, n2)
        p_j = float(cum[-1])
        power += p_j
        q = (rng.permutation(M) + 0.5) / M * p_j
        kr.append(np.interp(q, cum, k))
        th.append(np.pi * (np.arange(M) + rng.uniform()) / M)
        amp.append(np.full(M, math.sqrt(2.0 * p_j / M)))
    kr, th, amp = np.concatenate(kr), np.concatenate(th), np.concatenate(amp)
    phase = rng.uniform(0.0, 2 * np.pi, kr.size)
    if abs(waviness - 1.0) < 1e-12:
        band_var = C * math.log(n2 / n1)
    else:
        band_var = C * (n1 ** (1 - waviness) - n2 ** (1 - waviness)) / (waviness - 1)
    return IsoField(cls, gd0, (float(n1), float(n2)), int(seed), float(waviness), kr * np.cos(th), kr * np.sin(th),
                    amp, phase, math.sqrt(band_var), math.sqrt(power))
