"""The C build of the shear law (``_shear.c``) and of the soil's per-period update (``_soil.c``, both on
``_shear.h``): compiled on first use into one library, loaded with ctypes.

A Python update before every physics step costs several times the step itself (measured: bench/rtf.py), so
the control period's loop (belt speeds, shear forces, mj_step) runs in C.  The library is built once per
source, mujoco release, Python and CPU, against the headers the mujoco wheel ships, into
``$POLIBOT_CACHE`` (default ``~/.cache/polibot_sim``), optimised for the CPU it runs on (:data:`FLAGS`; IEEE
arithmetic kept: no fused multiply-add, no reassociation, so the results are those of a plain ``-O2`` build to the
bit; a compiler that refuses ``-march=native`` builds without it).  Without a C compiler the numpy implementation
(:class:`polibot_sim.physics.track.ShearTrack`) runs instead, with the same results; ``POLIBOT_SHEAR=numpy``
forces it.
"""
from __future__ import annotations

import ctypes as C
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import mujoco
import numpy as np

_SRC = Path(__file__).with_name("_shear.c")
_SOURCES = (_SRC, _SRC.with_name("_soil.c"))  # compiled together
_HEADER = _SRC.with_name("_shear.h")
_LIB = None
_FAILED = False

# -O3 and the CPU's own instructions: the shear law 16-24 % faster than -O2 on this machine's AMD EPYC, the same runs
# to the bit (bench/shear_flags.py); -ffp-contract=off: no a*b+c fused into one rounding (C99 allows it, -std=c99
# in GCC already turns it off: said here, not left to the dialect); -fno-math-errno: sqrt as one instruction (errno
# is not read)
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno")
_I = C.POINTER(C.c_int)
_D = C.POINTER(C.c_double)


_LAW = ("K", "tau_d", "j_max", "mu_s", "mu_d", "v_s", "v_d", "mu_lat", "tau_r", "N_r")


class _Ctx(C.Structure):
    _fields_ = ([(n, C.c_int) for n in ("n", "nside", "hull", "nk")]
                + [(n, _I) for n in ("gid", "geomk", "side", "vbody", "root", "up_fwd", "up_rev")]
                + [(n, _D) for n in ("u", "radius", "ds_fwd", "ds_rev")]
                + [(n, _I) for n in ("kgeom", "kstart", "kcount")] + [("ksign", _D), ("geom_to_k", _I)]
                + [(n, C.c_double) for n in _LAW]
                + [(n, _D) for n in ("j", "jnew", "N", "nrm", "force", "traction", "xfrc_base")]
                + [("cohesion", _D), ("tan_phi", C.c_double), ("N_acc", _D), ("margin0", _D), ("margin1", _D),
                   ("tanphi_p", _D), ("K_p", _D), ("tau_r_p", _D), ("tau_d_p", _D),
                   ("firm_p", _I), ("rut_p", _D)])


class SoilCtx(C.Structure):
    """_soil.c's SoilCtx: the soil law's constants and the arrays it updates in place (polibot_sim.physics.soil)."""
    _fields_ = ([(n, C.c_int) for n in ("nb", "surf", "nprof", "hbed")]
                + [(n, C.c_double) for n in ("dx", "N_ref", "h_rut", "v_r", "b", "D", "k_c", "tau", "slope", "g_max",
                                             "mass")]
                + [(n, _D) for n in ("inertia", "across", "l", "area", "area_g", "inner", "n_inner", "prof_x", "prof_h",
                                     "w_scale", "k_g", "n_g", "k0_g", "Au_g")]
                + [("firm_g", _I)]
                + [(n, _D) for n in ("p_f", "z", "z_s", "resist", "rut", "bed", "m0", "m1")])


def _cache_dir() -> Path:
    return Path(os.environ.get("POLIBOT_CACHE") or Path.home() / ".cache" / "polibot_sim")


def _cpu() -> bytes:
    """What a -march=native build depends on: the CPU's model and instruction sets (Linux: the first processor of
    /proc/cpuinfo), else the platform's words for it."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
        first = text.split("\n\n", 1)[0]
        keep = [ln for ln in first.splitlines() if ln.split(":")[0].strip() in ("model name", "flags")]
        return "\n".join(keep).encode()
    except OSError:
        import platform
        return f"{platform.machine()} {platform.processor()}".encode()


def _build() -> Path:
    mj = Path(mujoco.__file__).parent
    libs = sorted(mj.glob("libmujoco.so*"))
    if not libs:
        raise OSError(f"no libmujoco.so in {mj}")
    src = b"".join(p.read_bytes() for p in (*_SOURCES, _HEADER))
    key = hashlib.sha1(src + mujoco.__version__.encode() + sys.version.encode() + " ".join(FLAGS).encode()
                       + _cpu()).hexdigest()[:16]
    out = _cache_dir() / f"shear-{key}.so"
    if out.exists():
        return out
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("no C compiler (cc, gcc) on PATH")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        tmp_out = Path(tmp) / out.name
        for flags in (FLAGS, [f for f in FLAGS if f != "-march=native"]):
            cmd = [cc, *flags, "-shared", "-fPIC", "-std=c99", f"-I{mj / 'include'}", *map(str, _SOURCES), "-o",
                   str(tmp_out), str(libs[0]), f"-Wl,-rpath,{mj}", "-lm"]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode == 0:
                break
        if r.returncode != 0:
            why = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit status {r.returncode}"
            raise OSError(f"compiling {' and '.join(p.name for p in _SOURCES)} failed: {why}")
        os.replace(tmp_out, out)  # atomic: a concurrent build sees either nothing or the whole library
    return out


def library():
    """The loaded C library, or None (no compiler, POLIBOT_SHEAR=numpy): the numpy path then runs."""
    global _LIB, _FAILED
    if _LIB is not None or _FAILED:
        return _LIB
    if os.environ.get("POLIBOT_SHEAR", "").lower() == "numpy":
        _FAILED = True
        return None
    try:
        lib = C.CDLL(str(_build()))
        lib.shear_update.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(_Ctx), C.c_double, _D]
        lib.shear_update.restype = None
        lib.shear_period.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(_Ctx), C.c_int, C.c_int, _D, C.c_double, _I]
        lib.shear_period.restype = None
        lib.soil_update.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(_Ctx), C.POINTER(SoilCtx), C.c_double, C.c_int,
                                    _D, C.c_int, C.c_int, C.c_int, _D]
        lib.soil_update.restype = C.c_int
        _LIB = lib
    except OSError as exc:
        warnings.warn(f"the C shear law is unavailable ({exc}); using the numpy implementation (slower)")
        _FAILED = True
    return _LIB


class CShear:
    """Binds a ShearTrack's arrays to the C library (the arrays stay owned by the ShearTrack)."""

    def __init__(self, track, lib):
        self.lib, self.t = lib, track
        t = track
        self._keep = {}

        def ip(name, a):
            a = np.ascontiguousarray(a, dtype=np.int32)
            self._keep[name] = a
            return a.ctypes.data_as(_I)

        def dp(a):
            assert a.dtype == np.float64 and a.flags.c_contiguous
            return a.ctypes.data_as(_D)

        def dconst(name, a):
            a = np.ascontiguousarray(a, dtype=np.float64)
            self._keep[name] = a
            return a.ctypes.data_as(_D)

        p = t.p
        t.jnew = np.zeros_like(t.j)
        t.nrm = np.zeros((t.n, 3))
        self.ctx = _Ctx(
            t.n, len(t.belt_speed), int(t.hull), t.n_geom,
            ip("gid", t.pt_gid), ip("geomk", t.pt_geom), ip("side", t.pt_side), ip("vbody", t.pt_vbody),
            ip("root", t.pt_root), ip("up_fwd", t.up_fwd), ip("up_rev", t.up_rev),
            dconst("u", t.pt_u), dconst("radius", t.pt_radius), dconst("ds_fwd", t.ds_fwd), dconst("ds_rev", t.ds_rev),
            ip("kgeom", t.geoms), ip("kstart", t.start), ip("kcount", t.count), dconst("ksign", t.gsign),
            ip("geom_to_k", t.geom_to_k),
            *(float(p[k]) for k in _LAW),
            dp(t.j), dp(t.jnew), dp(t.load), dp(t.nrm), dp(t.force), dp(t.traction), dp(t.xfrc_base),
            None, 0.0, None, None, None,  # the soil's fields: firm ground has none (set_soil)
            None, None, None, None, None)
        self._m, self._d = t.m._address, t.d._address
        self._vb = np.zeros(2)
        self._scale = np.ones(2)
        self._dof = np.zeros(2, dtype=np.int32)
        self._pctx = C.pointer(self.ctx)
        # pointers made once (a ctypes conversion per call costs more than the law's arithmetic)
        self._vb_p, self._scale_p = self._vb.ctypes.data_as(_D), self._scale.ctypes.data_as(_D)
        self._dof_p = self._dof.ctypes.data_as(_I)
        self._upd, self._per = lib.shear_update, lib.shear_period

    def set_soil(self, cohesion: np.ndarray, tan_phi: float, load_sum: np.ndarray, margin0: np.ndarray,
                 margin1: np.ndarray, zones=None, rut=None) -> None:
        """Soil strength instead of the Coulomb law's: c A_i + N_i tan(phi) per point, each step's loads added
        into *load_sum*, the belt geoms' margins ramped from *margin0* to *margin1* over a period, each point's
        share lying in its rut *rut* (polibot_sim.physics.soil; the arrays stay the caller's)."""
        a = np.ascontiguousarray(cohesion, dtype=np.float64)
        assert load_sum.dtype == np.float64 and load_sum.flags.c_contiguous
        self._keep["cohesion"], self._keep["N_acc"] = a, load_sum
        self.ctx.cohesion = a.ctypes.data_as(_D)
        self.ctx.tan_phi = float(tan_phi)
        self.ctx.N_acc = load_sum.ctypes.data_as(_D)
        if zones is not None:  # per point: tan(phi), K, tau_r, tau_d, firm (arrays the caller updates in place)
            tanphi_p, K_p, tau_r_p, tau_d_p, firm_p = zones
            for name, arr, dt in (("tanphi_p", tanphi_p, np.float64), ("K_p", K_p, np.float64),
                                  ("tau_r_p", tau_r_p, np.float64), ("tau_d_p", tau_d_p, np.float64),
                                  ("firm_p", firm_p, np.int32)):
                assert arr.dtype == dt and arr.flags.c_contiguous and len(arr) == self.t.n
                self._keep[name] = arr
                setattr(self.ctx, name, arr.ctypes.data_as(_D if dt == np.float64 else _I))
        if rut is not None:
            assert rut.dtype == np.float64 and rut.flags.c_contiguous and len(rut) == self.t.n
            self._keep["rut_p"] = rut
            self.ctx.rut_p = rut.ctypes.data_as(_D)
        for name, arr in (("margin0", margin0), ("margin1", margin1)):
            assert arr.dtype == np.float64 and arr.flags.c_contiguous and len(arr) == self.t.n_geom
            self._keep[name] = arr
            setattr(self.ctx, name, arr.ctypes.data_as(_D))

    def update(self, dt: float, belt_speed) -> None:
        self._vb[:] = belt_speed
        self._upd(self._m, self._d, self._pctx, dt, self._vb_p)

    def period(self, nsub: int, voltage: bool, scale, r: float, dof) -> None:
        self._scale[:] = scale
        self._dof[:] = dof
        self._per(self._m, self._d, self._pctx, nsub, int(voltage), self._scale_p, r, self._dof_p)


class CSoil:
    """Binds a SoilLaw's arrays to the C update (the arrays stay owned by the SoilLaw, which updates some of them in
    place: the zones' per-geom ground, its state).  *consts*: SoilCtx's ints and doubles by name; *arrays*: its
    pointer fields by name (float64, or int32 for firm_g)."""

    def __init__(self, shear: CShear, consts: dict, arrays: dict):
        self.shear = shear
        self._keep = {}
        kw = dict(consts)
        for name, a in arrays.items():
            dt = np.int32 if name == "firm_g" else np.float64
            assert a.dtype == dt and a.flags.c_contiguous, name
            self._keep[name] = a
            kw[name] = a.ctypes.data_as(_I if dt == np.int32 else _D)
        self.ctx = SoilCtx(**kw)
        self._pctx = C.pointer(self.ctx)
        self.wrench = np.zeros(6)
        self._w_p = self.wrench.ctypes.data_as(_D)
        self._win, self._win_p = None, None
        self._fn = shear.lib.soil_update

    def update(self, T: float, n_acc: int, win: np.ndarray, w0: tuple[int, int]) -> int:
        """One period's update over the rut window *win* (its first cell *w0*); 1 / 0: a resistance or none (the
        wrench in ``wrench``), -1: a cell outside the window (nothing changed)."""
        if win is not self._win:
            assert win.dtype == np.float64 and win.flags.c_contiguous and win.shape[0] == win.shape[1]
            self._win, self._win_p = win, win.ctypes.data_as(_D)
        sh = self.shear
        return self._fn(sh._m, sh._d, sh._pctx, self._pctx, T, n_acc, self._win_p, win.shape[0], int(w0[0]),
                        int(w0[1]), self._w_p)
