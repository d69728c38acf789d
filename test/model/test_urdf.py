"""The URDF generated from the config: parsed by MuJoCo's own URDF importer, and its kinematics against the twin's."""
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from polibot_sim.config import load_config
from polibot_sim.model.urdf import joint_transforms, robot_tree, static_transforms, urdf_from_config
from polibot_sim.physics.core import Twin
from polibot_sim.sensors import SensorSuite
from polibot_sim.sensors.imu import quat_mul

ROOT = Path(__file__).resolve().parents[2]
FRAMES = ("base_link", "imu_link", "gps_link", "gps_aux_link")


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def urdf(cfg):
    return urdf_from_config(cfg)


def test_mujoco_parses_the_urdf_with_the_robots_mass_and_joints(cfg, urdf):
    root = ET.fromstring(urdf)
    links = {el.get("name") for el in root.iter("link")}
    joints = {el.get("name"): el.get("type") for el in root.iter("joint")}
    assert set(FRAMES) <= links
    assert joints["left_sprocket_joint"] == joints["right_sprocket_joint"] == "continuous"
    # one tree: every link but base_link is the child of exactly one joint
    children = [el.find("child").get("link") for el in root.iter("joint")]
    assert sorted(children) == sorted(links - {"base_link"})
    # MuJoCo's importer (static links kept as bodies, so their mass stays on them)
    m = mujoco.MjModel.from_xml_string(urdf.replace('<robot name="polibot">', '<robot name="polibot"><mujoco>'
                                                    '<compiler fusestatic="false"/></mujoco>', 1))
    # the twin's mass is the paper's weighed 97 kg (config inertia.mass); the URDF must carry all of it
    assert float(np.sum(m.body_mass)) == pytest.approx(cfg["inertia.mass"], rel=1e-6)
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)}
    assert {n for n, t in joints.items() if t != "fixed"} == names
    # the sprockets turn about y (REP-103: y left), at +/- half the track gauge
    for side, sign in (("left", 1), ("right", -1)):
        j = m.joint(f"{side}_sprocket_joint")
        np.testing.assert_allclose(m.jnt_axis[j.id], [0, 1, 0], atol=1e-12)
        assert m.body_pos[m.jnt_bodyid[j.id]][1] == pytest.approx(sign * cfg["geometry.track_gauge"] / 2)
    # the sensor frames sit where the config puts them (sensors.*_position, in base_link)
    for frame in ("imu_link", "gps_link", "gps_aux_link"):
        np.testing.assert_allclose(m.body(frame).pos, cfg[f"sensors.{frame.replace('_link', '_position')}"], atol=1e-9)


def _rel(d, parent_body, child_body):
    """Pose of a child body in its parent body's frame (MuJoCo's forward kinematics)."""
    Rp = d.xmat[parent_body].reshape(3, 3)
    xyz = Rp.T @ (d.xpos[child_body] - d.xpos[parent_body])
    qp = d.xquat[parent_body] * np.array([1, -1, -1, -1])
    return xyz, quat_mul(qp, d.xquat[child_body])


def test_joint_frames_follow_the_twins_kinematics(cfg):
    """TF from a joint state (URDF tree + joint positions) equals MuJoCo's forward kinematics of the twin."""
    tw = Twin(cfg)
    sensors = SensorSuite(tw, cfg, noise=False)
    m, d = tw.model, tw.data
    tree = robot_tree(m, sensors.joint_names)
    rng = np.random.default_rng(4)
    for j in tree.movable:  # a pose far from the design one: every joint moved
        jid = m.joint(j.name).id
        lo, hi = m.jnt_range[jid] if m.jnt_limited[jid] else (-math.pi, math.pi)
        d.qpos[m.jnt_qposadr[jid]] = rng.uniform(lo, hi)
    mujoco.mj_kinematics(m, d)
    q = {n: d.qpos[m.jnt_qposadr[m.joint(n).id]] for n in sensors.joint_names}  # what /joint_states names
    body = {f"{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)}_link": b for b in range(1, m.nbody)}
    body["base_link"] = m.body("hull").id
    got = joint_transforms(tree, list(q), list(q.values()))
    assert len(got) == len(sensors.joint_names) == 12
    for parent, child, xyz, quat in got:
        want_xyz, want_q = _rel(d, body[parent], body[child])
        np.testing.assert_allclose(xyz, want_xyz, atol=1e-9, err_msg=child)
        assert abs(float(np.dot(quat, want_q))) == pytest.approx(1.0, abs=1e-9), child  # q and -q alike
    for parent, child, xyz, quat in static_transforms(tree):
        if child in FRAMES:  # sensor frames: MuJoCo sites on the hull
            s = m.site(child).id
            R = d.xmat[body[parent]].reshape(3, 3)
            np.testing.assert_allclose(d.xpos[body[parent]] + R @ xyz, d.site_xpos[s], atol=1e-9, err_msg=child)


def test_model_cli_writes_the_same_urdf(tmp_path, urdf):
    out = tmp_path / "polibot.urdf"
    r = subprocess.run([sys.executable, "-m", "polibot_sim", "model", "--urdf", str(out)], capture_output=True,
                       text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == urdf


def _frame_geoms(m, d, root: int) -> list[tuple[str, tuple, np.ndarray, np.ndarray]]:
    """(shape, size, centre, axis) of every geom of the bodies below *root*, in *root*'s frame; a capsule as URDF
    draws it: its cylinder and its two end spheres; sizes as URDF gives them (box edges, cylinder radius and
    length, sphere radius)."""
    G = mujoco.mjtGeom
    R0, p0 = d.xmat[root].reshape(3, 3), d.xpos[root]
    out = []
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b == 0:
            continue
        t, s = int(m.geom_type[g]), m.geom_size[g]
        c = R0.T @ (d.geom_xpos[g] - p0)
        z = R0.T @ d.geom_xmat[g].reshape(3, 3)[:, 2]
        if t == G.mjGEOM_BOX:
            out.append(("box", tuple(2 * s), c, R0.T @ d.geom_xmat[g].reshape(3, 3)))
        elif t in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
            out.append(("cylinder", (s[0], 2 * s[1]), c, z))
            if t == G.mjGEOM_CAPSULE:
                out += [("sphere", (s[0],), c + k * s[1] * z, None) for k in (1, -1)]
        elif t == G.mjGEOM_SPHERE:
            out.append(("sphere", (s[0],), c, None))
    return out


def _same(a, b) -> bool:
    if a[0] != b[0] or not np.allclose(a[1], b[1], atol=1e-7) or not np.allclose(a[2], b[2], atol=1e-7):
        return False
    if a[0] == "cylinder":  # the axis, either way
        return abs(abs(float(np.dot(a[3], b[3]))) - 1) < 1e-7
    if a[0] == "box":  # the same box: the axes may be permuted only with the edges (sizes compared above)
        return np.allclose(np.abs(a[3].T @ b[3]), np.eye(3), atol=1e-6)
    return True


def test_urdf_visuals_are_the_twins_geoms_and_stand_on_the_ground(cfg, urdf):
    """RobotModel draws what the twin simulates: MuJoCo's importer, keeping the URDF's visuals, gives every geom of
    the twin (hull, belly, sprockets, arms, road wheels, the belt's pads and runs) at its design-pose place and size;
    and the belt's pads reach down to the ground under base_link (config geometry.ground_depth)."""
    root = ET.fromstring(urdf)
    assert all(v.find("material/color") is not None for v in root.iter("visual"))
    m_u = mujoco.MjModel.from_xml_string(urdf.replace('<robot name="polibot">', '<robot name="polibot"><mujoco>'
                                                      '<compiler fusestatic="false" discardvisual="false"/></mujoco>',
                                                      1))
    d_u = mujoco.MjData(m_u)
    mujoco.mj_kinematics(m_u, d_u)
    got = _frame_geoms(m_u, d_u, m_u.body("base_link").id)
    tw = Twin(cfg)
    d = mujoco.MjData(tw.model)  # the design pose: every joint at 0
    mujoco.mj_kinematics(tw.model, d)
    want = _frame_geoms(tw.model, d, tw.model.body("hull").id)
    assert len(got) == len(want) > 60
    unmatched = list(got)
    for w in want:
        hit = next((i for i, g in enumerate(unmatched) if _same(w, g)), None)
        assert hit is not None, f"no URDF visual for the twin's {w[0]} {w[1]} at {np.round(w[2], 4)}"
        unmatched.pop(hit)
    # the lowest point of the spheres and of the cylinders lying down (the pads' ends, the wheels): centre - radius
    lowest = min(g[2][2] - g[1][0] for g in got if g[0] == "sphere" or (g[0] == "cylinder" and abs(g[3][2]) < 1e-9))
    assert lowest == pytest.approx(-cfg["geometry.ground_depth"], abs=1e-9)
