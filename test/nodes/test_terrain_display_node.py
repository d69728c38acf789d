"""The scene for viewers from the simulator node over real DDS: /terrain/markers reaches a subscriber that comes after
it was published (transient local) and is the ground the twin stands on; driving re-centres it on the robot; the
trail of /ground_truth/path is the ground truth's own poses and /gps/path the fixes in odom."""
import math
from pathlib import Path as FilePath

import numpy as np
import pytest
from ros_client import ros_domain, wait_for_text

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ros")]
pytest.importorskip("rclpy")
from geometry_msgs.msg import Twist, Vector3  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sim_node import simulator  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from polibot_sim.nodes.terrain_display import TRAIL_STEP  # noqa: E402
from polibot_sim.terrain.display import DisplayGrid, height_on_triangles  # noqa: E402

DOMAIN_ID = ros_domain(120)
TERRAIN = "iso_f"
RTF = 2.0  # the simulator's pace: a 1 m drive in about 1.2 s of wall time
SPEED = 0.5  # m/s
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def world():
    """The ground the node's twin stands on, as the node names it (terrain.world.live_ground: a 2-D world, or a 1-D
    terrain shown through terrain.display.terrain_world)."""
    from polibot_sim.terrain import make_terrain
    from polibot_sim.terrain.display import terrain_world
    from polibot_sim.terrain.world import World, live_ground
    ground = live_ground(TERRAIN)
    return ground if isinstance(ground, World) else terrain_world(make_terrain(ground))


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    log = tmp_path_factory.mktemp("scene") / "simulator.log"
    with simulator(log, DOMAIN_ID, terrain=TERRAIN, noise=False, real_time_factor=RTF) as client:
        wait_for_text(log, "terrain display: /terrain/markers", 60.0, client.proc)  # published: what comes is late
        client.subscribe("/terrain/markers", MarkerArray, LATCHED)
        client.subscribe("/ground_truth/path", Path, LATCHED)
        client.subscribe("/gps/path", Path, LATCHED)
        yield client


def _terrain(msg: MarkerArray) -> Marker:
    (m,) = [k for k in msg.markers if k.ns == "terrain"]
    return m


def _corners(m: Marker) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in m.points]).reshape(-1, 3, 3)


def _on_ground(world, corners: np.ndarray, robot) -> None:
    """Vertices on World.z (1e-9 m): every one within 3 m of the robot, and 300 drawn from the rest."""
    v = np.unique(corners.reshape(-1, 3), axis=0)
    near = np.hypot(v[:, 0] - robot[0], v[:, 1] - robot[1]) <= 3.0
    rest = np.flatnonzero(~near)
    pick = np.concatenate([np.flatnonzero(near), np.random.default_rng(0).choice(rest, min(300, len(rest)), False)])
    assert near.sum() > 100
    np.testing.assert_allclose(v[pick, 2], world.z(v[pick, 0], v[pick, 1]), atol=1e-9)


def _robot(sim) -> np.ndarray:
    _, odom = sim.messages("/ground_truth/odom")[-1]
    p = odom.pose.pose.position
    return np.array([p.x, p.y, p.z])


def test_the_terrain_reaches_a_late_subscriber_and_is_the_ground_under_the_robot(sim, world):
    sim.wait_for(lambda: sim.counts["/terrain/markers"], 20.0, "/terrain/markers to a late subscriber")
    msgs = sim.messages("/terrain/markers")
    assert len(msgs) == 1  # the newest, kept by the durable queue
    m = _terrain(msgs[0][1])
    assert m.type == Marker.TRIANGLE_LIST and m.header.frame_id == "odom" and len(m.points) % 3 == 0
    c = _corners(m)
    x, y, _ = _robot(sim)
    _on_ground(world, c, (x, y))
    under = height_on_triangles(c, x, y)[0]
    assert abs(under - float(world.z(x, y))) < 0.01  # the 1 cm, under the robot (a cell's interpolation)


def test_driving_recentres_the_terrain_on_the_robot_and_grows_the_trail(sim, world):
    grid = DisplayGrid()  # the node's defaults
    sim.wait_for(lambda: sim.counts["/terrain/markers"], 20.0, "the first /terrain/markers")
    start = _robot(sim)
    sim.hold(Twist(linear=Vector3(x=SPEED)))
    sim.wait_for(lambda: sim.counts["/terrain/markers"] >= 2, 30.0, "a re-centred /terrain/markers")
    sim.release()
    x, y, _ = _robot(sim)
    assert x - start[0] > grid.fine_half / 2  # it drove past the re-centring distance
    c = _corners(_terrain(sim.messages("/terrain/markers")[-1][1]))
    xs = np.unique(np.round(c[:, :, 0].ravel() / grid.spacing).astype(int))
    near = np.arange(round((x - grid.fine_half / 2) / grid.spacing), round((x + grid.fine_half / 2) / grid.spacing))
    assert set(near) <= set(xs)  # the robot stands on the fine square of the newest window
    _on_ground(world, c, (x, y))

    sim.wait_for(lambda: sim.counts["/ground_truth/path"] and sim.counts["/gps/path"], 20.0, "the paths")
    poses = sim.messages("/ground_truth/path")[-1][1].poses
    pts = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses])
    assert len(pts) > 0.8 * (x - start[0]) / TRAIL_STEP  # a pose every TRAIL_STEP of the drive
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) >= TRAIL_STEP - 1e-12)
    odom = {(o.header.stamp.sec, o.header.stamp.nanosec): o.pose.pose.position
            for _, o in sim.messages("/ground_truth/odom")}
    same = [(p, odom[(p.header.stamp.sec, p.header.stamp.nanosec)]) for p in poses
            if (p.header.stamp.sec, p.header.stamp.nanosec) in odom]
    assert len(same) > len(poses) / 2
    for p, o in same:  # the trail's poses are ground-truth samples
        assert (p.pose.position.x, p.pose.position.y, p.pose.position.z) == (o.x, o.y, o.z)
    _gnss_path_is_the_fixes(sim)


def _gnss_path_is_the_fixes(sim) -> None:
    """Each /gps/path pose: its /gps/fix (same stamp) in ENU about the node's geodetic origin (the config's)."""
    import pymap3d

    from polibot_sim.config import load_config
    lat0, lon0, h0 = load_config()["sensors.geodetic_origin"]
    fixes = {(f.header.stamp.sec, f.header.stamp.nanosec): f for _, f in sim.messages("/gps/fix")}
    poses = sim.messages("/gps/path")[-1][1].poses
    checked = 0
    for p in poses:
        f = fixes.get((p.header.stamp.sec, p.header.stamp.nanosec))
        if f is not None:
            e, n, u = pymap3d.geodetic2enu(f.latitude, f.longitude, f.altitude, lat0, lon0, h0)
            q = p.pose.position
            assert math.dist((q.x, q.y, q.z), (e, n, u)) < 1e-6
            checked += 1
    assert checked >= 3


RVIZ_TYPES = {"rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
              "rviz_default_plugins/Path": "nav_msgs/msg/Path",
              "rviz_default_plugins/RobotModel": "std_msgs/msg/String"}


def _viewer_topics() -> dict[str, str]:
    """topic -> the type the shipped viewer configs expect on it: config/polibot.rviz's displays, and the live 3D
    panel (and the map's /gps/fix) of config/foxglove_layout.json."""
    import json

    import yaml
    root = FilePath(__file__).resolve().parents[2] / "config"
    out = {}
    for d in yaml.safe_load((root / "polibot.rviz").read_text())["Visualization Manager"]["Displays"]:
        topic = (d.get("Topic") or d.get("Description Topic") or {}).get("Value")
        if topic:
            out[topic] = RVIZ_TYPES[d["Class"]]
    live = json.loads((root / "foxglove_layout.json").read_text())["configById"]["3D!live"]
    kinds = {"/terrain/markers": "visualization_msgs/msg/MarkerArray"}
    for topic in live["topics"]:
        out.setdefault(topic, kinds.get(topic, "nav_msgs/msg/Path"))
    out[live["layers"]["urdf"]["topic"]] = "std_msgs/msg/String"
    out["/gps/fix"] = "sensor_msgs/msg/NavSatFix"
    return out


def test_the_viewer_configs_name_what_the_node_publishes(sim):
    want = _viewer_topics()
    assert {"/terrain/markers", "/ground_truth/path", "/gps/path", "/robot_description", "/gps/fix"} <= set(want)

    def seen():
        return dict(sim.node.get_topic_names_and_types())
    sim.wait_for(lambda: all(t in seen() for t in want), 20.0, f"the node's topics {sorted(want)}")
    got = seen()
    for topic, typ in want.items():
        assert got[topic] == [typ], (topic, got[topic])
