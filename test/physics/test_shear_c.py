"""The C shear law's build (polibot_sim/physics/shear_c.py): optimised for the CPU (FLAGS) and still IEEE
arithmetic, so its runs are a plain -O2 build's of the same source to the bit."""
import ctypes as C
import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest

from polibot_sim.config import load_config
from polibot_sim.physics import shear_c as SC
from polibot_sim.physics.core import Twin


def _plain_build(out: Path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or SC.library() is None:
        pytest.skip("no C compiler or no C build of the shear law here")
    mj = Path(mujoco.__file__).parent
    lib = sorted(mj.glob("libmujoco.so*"))[0]
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-std=c99", f"-I{mj / 'include'}", str(SC._SRC), "-o", str(out),
                    str(lib), f"-Wl,-rpath,{mj}", "-lm"], check=True)
    so = C.CDLL(str(out))
    so.shear_update.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(SC._Ctx), C.c_double, SC._D]
    so.shear_period.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(SC._Ctx), C.c_int, C.c_int, SC._D, C.c_double,
                                SC._I]
    return so


def _drive(cfg) -> tuple[np.ndarray, np.ndarray]:
    """A start, a straight and a pivot each way on flat ground: the pose and the belt's shear state after."""
    tw = Twin(cfg, "flat")
    for vl, vr in ((0.5, 0.5), (-0.5, 0.5), (0.4, -0.4)):
        tw.set_sprocket_speed(vl / tw.r_s, vr / tw.r_s)
        tw.advance(0.6)
    return tw.data.qpos.copy(), tw.ground.track.j.copy()


def test_the_optimised_build_runs_as_a_plain_o2_build_to_the_bit(tmp_path, monkeypatch):
    assert "-ffp-contract=off" in SC.FLAGS and not any("fast-math" in f or f == "-Ofast" for f in SC.FLAGS)
    cfg = load_config()
    cfg.set("track_ground.lateral_mu_factor", 1.3, source="test: the lateral law away from 1 (its own branch)")
    fast = _drive(cfg)
    monkeypatch.setattr(SC, "_LIB", _plain_build(tmp_path / "shear-O2.so"))
    plain = _drive(cfg)
    assert fast[0].tobytes() == plain[0].tobytes()
    assert fast[1].tobytes() == plain[1].tobytes()
