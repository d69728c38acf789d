"""The bags of the diagnosis' speed check (issue 25 item 4: every bag under 3 minutes, misspecified ones included,
diagnosed in <= 120 s): the bundled runs, and runs made here with ``fieldgen`` -- long manoeuvres with catalog
effects, and with physics the catalog cannot express (made by effects defined here, not in the catalog).

    python bench/speed_bags.py OUT            # generate the bags into OUT (those there are kept), list them

Used by ``bench/bench_diagnose.py --speed-set`` (which diagnoses each); a bag edited after reading (the
left-turn gyro error) is written as a pickled FieldData (``*.pkl``), which bench/diagnose_side_by_side.py reads.
"""
from __future__ import annotations

import dataclasses
import math
import pickle
import sys
from pathlib import Path

import numpy as np

from polibot_sim.effects import Param, make_effect
from polibot_sim.effects.catalog import Effect
from polibot_sim.physics.contracts import EffectAction
from polibot_sim.tools.fieldgen import Run, Segment

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ("asphalt_turns", "circle_r30", "strips_0.1", "strips_0.2", "bump_0.25")


class SideForce(Effect):
    """A steady push across the world's y axis on the hull (a cross wind, a cross slope the model's terrain
    lacks): no catalog effect pushes sideways."""
    name = "side_force"
    params = (Param("F", "N", -80.0, 80.0, 0.0, "force along world y"),)

    def control(self, view):
        return EffectAction(wrench=np.array([0.0, self.values["F"], 0.0, 0.0, 0.0, 0.0]))


class SpeedSlip(Effect):
    """The belts' ground speed short of omega r by a share growing with the speed (not with the traction, as the
    catalog's track slip): i = a |omega r| per side."""
    name = "speed_slip"
    params = (Param("a", "s/m", 0.0, 0.5, 0.0, "slip per m/s of belt speed"),)

    def control(self, view):
        v = np.abs(view.sprocket_speed()) * view.cfg["geometry.sprocket_pitch_radius"]
        s = 1.0 - self.values["a"] * v
        return EffectAction(belt_scale=(float(s[0]), float(s[1])))


def _figure_eight_and_squares() -> list[Segment]:
    segs = [Segment("stop", 1.0)]
    for sign in (1, -1):
        segs += [Segment("arc", 9.0, 0.5, 3.0 * sign), Segment("stop", 0.5)]
    for sign in (1, -1):
        for _ in range(4):
            segs += [Segment("straight", 3.0, 0.45), Segment("stop", 0.5), Segment("pivot", sign * math.pi / 2, 0.4),
                     Segment("stop", 0.5)]
    segs += [Segment("straight", 5.0, -0.5), Segment("stop", 0.5), Segment("arc", 12.0, 0.6, 6.0), Segment("stop", 1.0)]
    return segs


LONG = Run("long_loop", "flat", _figure_eight_and_squares(), "asphalt")


def made() -> dict[str, tuple]:
    """name -> (run, hidden effects, seed, note) of the generated bags."""
    return {
        "long_grade_slip_rr": (LONG, [make_effect("terrain_slope", grade_deg=4.0), make_effect("track_slip", k=0.3),
                                      make_effect("rolling_resistance", c_rr=0.06)], 61, "catalog: grade, slip, rr"),
        "long_skid_cog": (LONG, [make_effect("skid_resistance", mu_t=0.08), make_effect("cog_offset", dx=0.06)], 62,
                          "catalog: a look-alike pair together"),
        "long_side_force": (LONG, [SideForce(F=40.0)], 63, "outside the catalog: a sideways push"),
        "long_speed_slip": (LONG, [SpeedSlip(a=0.15)], 64, "outside the catalog: slip growing with speed"),
        "long_nominal": (LONG, [], 65, "nominal"),
    }


def left_turn_gyro(fd, share: float = 0.08):
    """The bag with its IMU heading gaining *share* of every left turn (a gyro scale error in left turns only)."""
    from scipy.spatial.transform import Rotation
    q = fd.imu.quat
    yaw = np.unwrap(Rotation.from_quat(q, scalar_first=True).as_euler("ZYX")[:, 0])
    dpsi = np.diff(yaw, prepend=yaw[0])
    extra = np.cumsum(np.where(dpsi > 0, share * dpsi, 0.0))
    turned = Rotation.from_euler("z", extra[:, None]) * Rotation.from_quat(q, scalar_first=True)
    return dataclasses.replace(fd, imu=dataclasses.replace(fd.imu, quat=turned.as_quat(scalar_first=True)))


def generate_all(out: Path) -> list[tuple[Path, str]]:
    """Every bag of the set: (path, note); the generated ones made into *out* unless there."""
    from polibot_sim.bags import read_field_bag
    from polibot_sim.tools.fieldgen import generate
    bags = [(ROOT / "bags" / b, "bundled") for b in BUNDLED]
    for name, (run, effs, seed, note) in made().items():
        p = out / name
        if not (p / "metadata.yaml").exists():
            generate(dataclasses.replace(run, name=name), out, effects=effs, seed=seed)
        bags.append((p, note))
    gyro = out / "long_left_turn_gyro.pkl"
    if not gyro.exists():
        gyro.write_bytes(pickle.dumps(left_turn_gyro(read_field_bag(out / "long_nominal"))))
    bags.append((gyro, "outside the catalog: a left-turn gyro error (the nominal long bag, edited)"))
    return bags


def main(argv) -> int:
    out = Path(argv[0] if argv else ROOT / "out" / "speed_bags")
    out.mkdir(parents=True, exist_ok=True)
    for p, note in generate_all(out):
        print(f"{p}  ({note})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
