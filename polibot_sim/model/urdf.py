"""The robot as URDF, generated from the compiled MuJoCo model (itself built from ``config/polibot.yaml``).

``polibot-sim model --urdf FILE`` writes it; the simulator node publishes it on ``/robot_description``
and broadcasts the same tree as TF.  Frames follow REP-103 (x forward, y left, z up) and REP-105
(``base_link`` on the robot; ``odom`` the world frame the node's ``odom -> base_link`` is given in):

* ``base_link``: the hull, origin at the midpoint of the sprocket centres (the paper's Table II reference);
* ``imu_link``, ``gps_link``, ``gps_aux_link``: fixed to ``base_link`` at the config's sensor positions;
* one link per moving part (``<body>_link``) on a joint of the MuJoCo model's name: ``left_sprocket_joint``,
  ``right_sprocket_joint`` (continuous, about y) and the suspension joints the simulator's
  ``/joint_states`` report (revolute swing arms, prismatic tensioners, with their travel);
* the belt pads under the road wheels, hinged at the axles in MuJoCo but not reported in the joint states,
  are fixed to their arm at the design pose (their ``<body>_link`` frames are the road-wheel axles).

Every link carries the MuJoCo body's mass and inertia (so the URDF weighs what the twin weighs) and
visuals of its geoms, in their MuJoCo colours (a capsule as its cylinder and a sphere at each end).  The tree and the
joint motion are also exposed as numbers (:func:`robot_tree`, :func:`joint_transforms`) for TF.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

SENSOR_FRAMES = ("imu_link", "gps_link", "gps_aux_link")
ROOT_BODY = "hull"
_PASSIVE_LIMITS = {"effort": "1000", "velocity": "10"}  # URDF requires them; the joints are passive


@dataclass
class UJoint:
    name: str
    kind: str  # fixed, continuous, revolute, prismatic
    parent: str
    child: str
    xyz: np.ndarray  # origin of the child in the parent at joint position 0
    quat: np.ndarray  # (w, x, y, z)
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    limit: tuple[float, float] | None = None


@dataclass
class RobotTree:
    links: list[str]
    joints: list[UJoint]
    inertial: dict[str, tuple[float, np.ndarray, np.ndarray, np.ndarray]]  # link -> (mass, pos, quat, diag)
    visuals: dict[str, list[tuple[str, tuple, np.ndarray, np.ndarray, tuple]]]  # link -> [(shape, size, pos, quat,
    #                                                                               rgba)]

    @property
    def movable(self) -> list[UJoint]:
        return [j for j in self.joints if j.kind != "fixed"]


def _name(m, kind, i) -> str:
    import mujoco
    return mujoco.mj_id2name(m, kind, i) or ""


def _link(body: str) -> str:
    return "base_link" if body == ROOT_BODY else f"{body}_link"


def robot_tree(m, joint_names=None) -> RobotTree:
    """The URDF tree of compiled MuJoCo model *m*.  *joint_names*: the joints that move (default: every
    hinge and slide whose name has no ``_pad``: the sprockets and the suspension, as the joint states)."""
    import mujoco
    O = mujoco.mjtObj
    root = m.body(ROOT_BODY).id
    links, joints, inertial, visuals = ["base_link"], [], {}, {}
    for b in range(1, m.nbody):
        body = _name(m, O.mjOBJ_BODY, b)
        link = _link(body)
        inertial[link] = (float(m.body_mass[b]), m.body_ipos[b].copy(), m.body_iquat[b].copy(),
                          m.body_inertia[b].copy())
        visuals[link] = _visuals(m, b)
        if b == root:
            continue
        links.append(link)
        parent = _link(_name(m, O.mjOBJ_BODY, int(m.body_parentid[b])))
        jnts = list(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]))
        if len(jnts) > 1 or (jnts and np.any(m.jnt_pos[jnts[0]] != 0)):
            raise ValueError(f"body {body}: URDF needs at most one joint at the body origin")
        j = jnts[0] if jnts else None
        jname = _name(m, O.mjOBJ_JOINT, j) if j is not None else ""
        moves = j is not None and (jname in joint_names if joint_names is not None else "_pad" not in jname)
        u = UJoint(jname if moves else f"{body}_fixed_joint", "fixed", parent, link, m.body_pos[b].copy(),
                   m.body_quat[b].copy())
        if moves:
            u.axis = m.jnt_axis[j].copy()
            limited = bool(m.jnt_limited[j])
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                u.kind = "revolute" if limited else "continuous"
            elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                u.kind = "prismatic"
                limited = True  # URDF: a prismatic joint has limits
            else:
                raise ValueError(f"joint {jname}: type {int(m.jnt_type[j])} has no URDF form")
            u.limit = (float(m.jnt_range[j][0]), float(m.jnt_range[j][1])) if limited else None
        joints.append(u)
    for s in range(m.nsite):
        name = _name(m, O.mjOBJ_SITE, s)
        if name in SENSOR_FRAMES:
            links.append(name)
            parent = _link(_name(m, O.mjOBJ_BODY, int(m.site_bodyid[s])))
            joints.append(UJoint(name.replace("_link", "_joint"), "fixed", parent, name, m.site_pos[s].copy(),
                                 m.site_quat[s].copy()))
    return RobotTree(links, joints, inertial, visuals)


def _visuals(m, b) -> list:
    """(shape, size, pos, quat, rgba) of body *b*'s geoms in URDF's shapes: a box, a cylinder (along its z), a sphere;
    a capsule is its cylinder and the spheres at its two ends (URDF has no capsule)."""
    import mujoco
    G = mujoco.mjtGeom
    out = []
    for g in np.flatnonzero(m.geom_bodyid == b):
        t, s, pos, quat = int(m.geom_type[g]), m.geom_size[g], m.geom_pos[g].copy(), m.geom_quat[g].copy()
        rgba = tuple(float(v) for v in m.geom_rgba[g])
        if t == G.mjGEOM_BOX:
            out.append(("box", tuple(2 * s), pos, quat, rgba))
        elif t in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
            out.append(("cylinder", (s[0], 2 * s[1]), pos, quat, rgba))
            if t == G.mjGEOM_CAPSULE:
                from ..sensors.imu import quat_to_matrix
                axis = quat_to_matrix(quat)[:, 2] * s[1]
                out += [("sphere", (s[0],), pos + sign * axis, np.array([1.0, 0, 0, 0]), rgba) for sign in (1, -1)]
        elif t == G.mjGEOM_SPHERE:
            out.append(("sphere", (s[0],), pos, quat, rgba))
    return out


# ----------------------------------------------------------------------------------------------------
# Numbers: orientations, joint motion
# ----------------------------------------------------------------------------------------------------

def quat_to_rpy(q_wxyz) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) of a quaternion (w, x, y, z)."""
    import warnings

    from scipy.spatial.transform import Rotation
    w, x, y, z = q_wxyz
    with warnings.catch_warnings():  # at pitch +-90 deg (a part along x) the angles are one of many that hold: fine
        warnings.filterwarnings("ignore", "Gimbal lock detected")
        return Rotation.from_quat([x, y, z, w]).as_euler("xyz")


def _axis_quat(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def joint_transform(j: UJoint, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(xyz, quat wxyz) of the child link in the parent link at joint position *q* (rad or m)."""
    from ..sensors.imu import quat_mul, quat_to_matrix
    if j.kind in ("revolute", "continuous"):
        return j.xyz.copy(), quat_mul(j.quat, _axis_quat(j.axis, q))
    if j.kind == "prismatic":
        return j.xyz + quat_to_matrix(j.quat) @ (np.asarray(j.axis) * q), j.quat.copy()
    return j.xyz.copy(), j.quat.copy()


def joint_transforms(tree: RobotTree, names, positions) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, xyz, quat) of every movable joint named in *names* (a joint state), at *positions*."""
    by_name = {j.name: j for j in tree.movable}
    out = []
    for n, q in zip(names, positions):
        j = by_name.get(n)
        if j is not None and math.isfinite(q):
            out.append((j.parent, j.child, *joint_transform(j, float(q))))
    return out


def static_transforms(tree: RobotTree) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, xyz, quat) of every fixed joint: the sensor frames and the road-wheel axles."""
    return [(j.parent, j.child, j.xyz, j.quat) for j in tree.joints if j.kind == "fixed"]


# ----------------------------------------------------------------------------------------------------
# XML
# ----------------------------------------------------------------------------------------------------

def _f(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _origin(parent, xyz, quat) -> None:
    ET.SubElement(parent, "origin", xyz=_f(xyz), rpy=_f(quat_to_rpy(quat)))


def to_urdf(tree: RobotTree, name: str = "polibot") -> str:
    robot = ET.Element("robot", name=name)
    robot.append(ET.Comment(" generated by polibot_sim from config/polibot.yaml (via the MuJoCo model); "
                            "frames per REP-103/REP-105 "))
    for link in tree.links:
        el = ET.SubElement(robot, "link", name=link)
        if link in tree.inertial and tree.inertial[link][0] > 0:
            mass, pos, quat, diag = tree.inertial[link]
            ine = ET.SubElement(el, "inertial")
            _origin(ine, pos, quat)
            ET.SubElement(ine, "mass", value=f"{mass:.9g}")
            ET.SubElement(ine, "inertia", ixx=f"{diag[0]:.9g}", ixy="0", ixz="0", iyy=f"{diag[1]:.9g}", iyz="0",
                          izz=f"{diag[2]:.9g}")
        for shape, size, pos, quat, rgba in tree.visuals.get(link, []):
            vis = ET.SubElement(el, "visual")
            _origin(vis, pos, quat)
            geo = ET.SubElement(ET.SubElement(vis, "geometry"), shape)
            if shape == "box":
                geo.set("size", _f(size))
            elif shape == "cylinder":
                geo.set("radius", f"{size[0]:.9g}")
                geo.set("length", f"{size[1]:.9g}")
            else:
                geo.set("radius", f"{size[0]:.9g}")
            # a material a colour, named by it (URDF materials are global by name)
            mat = ET.SubElement(vis, "material", name="rgba_" + "_".join(f"{v:.3g}" for v in rgba))
            ET.SubElement(mat, "color", rgba=_f(rgba))
    for j in tree.joints:
        el = ET.SubElement(robot, "joint", name=j.name, type=j.kind)
        _origin(el, j.xyz, j.quat)
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        if j.kind != "fixed":
            ET.SubElement(el, "axis", xyz=_f(j.axis))
        if j.kind in ("revolute", "prismatic"):
            ET.SubElement(el, "limit", lower=f"{j.limit[0]:.9g}", upper=f"{j.limit[1]:.9g}", **_PASSIVE_LIMITS)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def urdf_from_model(m, joint_names=None, name: str = "polibot") -> str:
    """URDF text of compiled MuJoCo model *m* (see the module docstring)."""
    return to_urdf(robot_tree(m, joint_names), name)


def urdf_from_config(cfg, suspension: str = "unlocked") -> str:
    """URDF text of the robot *cfg* describes (the model on flat ground; the terrain is not part of it)."""
    from ..sensors.suite import SPROCKET_JOINTS
    from ..terrain import make_terrain
    from .builder import build_model
    m, info = build_model(cfg, make_terrain("flat", mu=cfg["contact.mu_static"]), suspension)
    return urdf_from_model(m, list(SPROCKET_JOINTS) + list(info.suspension_joints))
