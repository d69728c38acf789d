"""scene_view's robot: the URDF's visuals placed link by link from the joint positions equal the twin's own
kinematics (polibot_sim.model.urdf.joint_transforms, itself checked against MuJoCo in test/model/test_urdf.py), and
a box visual keeps its size."""
import numpy as np

from polibot_sim.config import load_config
from polibot_sim.model.urdf import joint_transform, robot_tree, to_urdf
from polibot_sim.nodes.scene_view import link_poses, parse_urdf, pose, quat_matrix
from polibot_sim.physics.core import Twin
from polibot_sim.sensors import SensorSuite


def test_links_placed_from_joint_positions_are_the_urdfs_kinematics():
    tw = Twin(load_config())
    names = SensorSuite(tw, noise=False).joint_names
    tree = robot_tree(tw.model, names)
    u = parse_urdf(to_urdf(tree))
    rng = np.random.default_rng(5)
    q = {j.name: float(rng.uniform(*(j.limit or (-3.0, 3.0)))) for j in tree.movable}
    qb = np.array([0.9, 0.1, -0.2, 0.37])
    base = pose(quat_matrix(*(qb / np.linalg.norm(qb))), [3.0, -2.0, 0.4])  # base_link somewhere, tilted
    got = link_poses(u, base, {}, q)
    want = {"base_link": base}
    by_child = {j.child: j for j in tree.joints}

    def of(link):
        if link not in want:
            j = by_child[link]
            xyz, qj = joint_transform(j, q.get(j.name, 0.0))
            want[link] = of(j.parent) @ pose(quat_matrix(*qj), xyz)
        return want[link]
    for link in u.visuals:
        np.testing.assert_allclose(got[link], of(link), atol=1e-9, err_msg=link)
    hull = u.visuals["base_link"][0][0]  # the hull box's 6 faces: its extent is its size
    corners = np.concatenate(hull)
    np.testing.assert_allclose(np.ptp(corners, axis=0), [2 * s for s in tw.model.geom("hull_visual").size], atol=1e-9)
