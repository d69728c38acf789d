"""Vineyard (issue 23, "Vineyard (test)" and "Your own field (test)"): a robot drives down a lane on a 6 % slope and
turns on the headland into the next lane; its IMU reads the slope; a post it steers into stops it; on a PNG
heightmap the hull follows the ground; on a GeoTIFF DEM the GNSS fix lands where the DEM says.

The worlds are written here (short rows keep the runs short); the shipped vineyard is checked in test_world_files.
``pytest -s`` prints the figures."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from PIL import Image

from polibot_sim.physics.core import Twin
from polibot_sim.sensors import SensorSuite
from polibot_sim.terrain.vineyard import load_world
from polibot_sim.terrain.window import ground_pose

SPROCKET_R = 0.0838  # m: config geometry.sprocket_pitch_radius
GAUGE = 0.615  # m: config geometry.track_gauge
SLOPE = 0.06

ROWS = """rows: {count: 3, spacing: 2.5, length: 12, headland: 5}
posts: {spacing: 4, radius: 0.04, height: 1.8}
ground: {slope_along: 6.0}
start: {lane: 1, end: head}
"""


def _world(tmp_path_factory, text: str, name: str):
    d = tmp_path_factory.mktemp(name)
    (d / "w.yaml").write_text(text)
    return load_world(d / "w.yaml"), d


def _lane_turn_path(x0: float, y1: float, y2: float, x_turn: float, x_end: float) -> np.ndarray:
    """Down lane y1 to x_turn, a half circle to the left onto lane y2, back up it to x_end: points 5 cm apart."""
    a = np.stack([np.arange(x0, x_turn, 0.05), np.full(len(np.arange(x0, x_turn, 0.05)), y1)], axis=1)
    R, yc = (y2 - y1) / 2, (y1 + y2) / 2
    phi = np.linspace(-math.pi / 2, math.pi / 2, int(math.pi * R / 0.05))
    b = np.stack([x_turn + R * np.cos(phi), yc + R * np.sin(phi)], axis=1)
    c = np.stack([np.arange(x_turn, x_end, -0.05), np.full(len(np.arange(x_turn, x_end, -0.05)), y2)], axis=1)
    return np.concatenate([a, b, c])


def _pursue(tw: Twin, path: np.ndarray, v: float, look: float = 0.8) -> bool:
    """One control period of pure pursuit along *path* at *v* (sprocket speeds from the path's curvature, the
    heading error fed back); False once the path's end is reached."""
    x, y = tw.data.qpos[0], tw.data.qpos[1]
    yaw = tw.yaw()
    d = np.hypot(path[:, 0] - x, path[:, 1] - y)
    i = int(np.argmin(d))
    if i >= len(path) - 2:
        return False
    j = min(len(path) - 1, i + int(look / 0.05))
    alpha = math.atan2(path[j, 1] - y, path[j, 0] - x) - yaw
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    w = 2.0 * v * math.sin(alpha) / look * 1.5  # skid steering yaws less than its kinematic rate: 1.5x the turn
    tw.set_sprocket_speed((v - w * GAUGE / 2) / SPROCKET_R, (v + w * GAUGE / 2) / SPROCKET_R)
    return True


def _post_force(tw: Twin, d=None) -> float:
    """The normal force of every contact on a post geom now (N)."""
    if tw.posts is None:
        return 0.0
    m, d = tw.model, tw.data if d is None else d
    gids = set(tw.posts.gids.tolist())
    f6, total = np.zeros(6), 0.0
    for c in range(d.ncon):
        con = d.contact[c]
        if con.geom1 in gids or con.geom2 in gids:
            mujoco.mj_contactForce(m, d, c, f6)
            total += f6[0]
    return total


def _imu_grade_deg(sensors: SensorSuite) -> float:
    """The IMU's nose-up angle: asin of its forward axis' rise, deg."""
    w, x, y, z = sensors.read_imu().orientation
    return math.degrees(math.asin(2 * (x * z - w * y)))


@pytest.fixture(scope="module")
def lane_run(tmp_path_factory):
    """Down lane 1 of three 12 m rows on a 6 % slope, round the row end on the headland, up lane 2."""
    world, _ = _world(tmp_path_factory, ROWS, "rows")
    tw = Twin(terrain=world)
    sensors = SensorSuite(tw, noise=False)
    lanes = sorted({p.y for p in world.posts})
    y1, y2 = (lanes[0] + lanes[1]) / 2, (lanes[1] + lanes[2]) / 2
    path = _lane_turn_path(world.start[0], y1, y2, 13.0, 3.0)
    rec = {"t": [], "x": [], "y": [], "yaw": [], "grade": [], "post_n": [], "clear": []}
    tw.advance(0.3)
    z_rest = tw.data.qpos[2] - ground_pose(world, tw.data.qpos[0], tw.data.qpos[1], tw.yaw())[0]
    while _pursue(tw, path, 0.8) and tw.time < 60.0:
        tw.step()
        x, y, yaw = tw.data.qpos[0], tw.data.qpos[1], tw.yaw()
        for k, v in (("t", tw.time), ("x", x), ("y", y), ("yaw", yaw), ("grade", _imu_grade_deg(sensors)),
                     ("post_n", _post_force(tw)),
                     ("clear", tw.data.qpos[2] - ground_pose(world, x, y, yaw)[0] - z_rest)):
            rec[k].append(v)
    return world, tw, {k: np.array(v) for k, v in rec.items()}, (y1, y2)


def test_down_a_row_and_round_the_headland_into_the_next(lane_run):
    world, tw, r, (y1, y2) = lane_run
    assert tw.is_finite()
    b = world.bounds
    assert np.all((r["x"] > b[0]) & (r["x"] < b[1]) & (r["y"] > b[2]) & (r["y"] < b[3]))  # never off the world
    assert r["post_n"].max() == 0.0  # no post touched
    lane1 = (r["x"] > 1.0) & (r["x"] < 11.0) & (np.abs(np.cos(r["yaw"])) > 0.9) & (np.cos(r["yaw"]) > 0)
    lane2 = (r["x"] < 11.0) & (np.cos(r["yaw"]) < -0.9)
    print(f"\nlane 1: |y - centre| <= {np.abs(r['y'][lane1] - y1).max():.3f} m; lane 2: "
          f"<= {np.abs(r['y'][lane2] - y2).max():.3f} m; the turn reached x {r['x'].max():.2f} m; "
          f"hull height above the ground's plane within {np.abs(r['clear']).max() * 1e3:.1f} mm of its rest value")
    assert lane1.sum() > 500 and lane2.sum() > 300  # the robot drove both lanes
    assert np.abs(r["y"][lane1] - y1).max() < 0.3 and np.abs(r["y"][lane2] - y2).max() < 0.3  # in its lane
    assert r["x"][-1] < 4.0 and abs(math.cos(r["yaw"][-1]) + 1.0) < 0.02  # back up lane 2, facing -x
    # on the ground all the way (the suspension's travel is a few cm; a fall off an edge would be more)
    assert np.abs(r["clear"]).max() < 0.02


def test_the_imu_reads_the_six_percent_slope(lane_run):
    world, tw, r, _ = lane_run
    up = (r["x"] > 2.0) & (r["x"] < 10.0) & (np.cos(r["yaw"]) > 0.999)  # straight up lane 1
    down = (r["x"] > 4.0) & (r["x"] < 10.0) & (np.cos(r["yaw"]) < -0.999)  # straight down lane 2
    want = math.degrees(math.atan(SLOPE))
    print(f"\nIMU grade uphill {r['grade'][up].mean():.3f} deg, downhill {r['grade'][down].mean():.3f} deg; "
          f"atan(6 %) = {want:.3f} deg")
    assert up.sum() > 300 and down.sum() > 300
    assert abs(r["grade"][up].mean() - want) < 0.3
    assert abs(r["grade"][down].mean() + want) < 0.3


@pytest.fixture(scope="module")
def post_run(tmp_path_factory):
    """Straight at a post 1.5 m ahead, the belts at 0.6 m/s: 2 s of approach, 2 s against it (every physics step
    recorded: the forces ring at the control period, so samples once a period would alias)."""
    world, _ = _world(tmp_path_factory, "rows: {count: 2, spacing: 2.5, length: 20, headland: 5}\n"
                                        "posts: {spacing: 5, radius: 0.04, height: 1.8}\n"
                                        "start: {x: 3.0, y: -1.25, yaw_deg: 0}\n", "post")
    tw = Twin(terrain=world)
    v = 0.6
    tw.set_sprocket_speed(v / SPROCKET_R, v / SPROCKET_R)
    rec = []

    def after_each_physics_step(d):  # the ground's pull on the robot (the shear law's xfrc) and the post's push
        rec.append((d.time, d.qpos[0], d.qvel[0], _post_force(tw, d), d.xfrc_applied[:, 0].sum()))
    while tw.time < 4.0:
        tw.step(record=after_each_physics_step)
    return world, tw, np.array(rec)


def test_a_robot_that_steers_into_a_post_stops_against_it(post_run):
    import polibot_sim.model.posts as P
    world, tw, rec = post_run
    t, x, vx, fp, tr = rec.T
    post = next(p for p in world.posts if p.x == 5.0 and p.y == -1.25)
    b = mujoco.mj_name2id(tw.model, mujoco.mjtObj.mjOBJ_GEOM, "bumper")
    front = tw.model.geom_pos[b, 0] + tw.model.geom_size[b, 0]  # the bumper's front, from base_link
    late = t > 3.0
    mg = 97.0 * 9.81  # config inertia.mass
    print(f"\nstopped at x {x[-1]:.4f} m (bumper on the post at {post.x - post.radius - front:.4f}); "
          f"speed {np.abs(vx[late]).max():.4f} m/s; post force {fp[late].mean():.1f} N, traction "
          f"{tr[late].mean():.1f} N, mu_d m g {0.7 * mg:.1f} N")
    assert abs(x[-1] - (post.x - post.radius - front)) < 0.01  # against it (the contact's penetration: mm)
    assert np.abs(vx[late]).max() < 0.01 and fp[t < 2.0].max() == 0.0  # still, and free before
    # at rest, the post holds what the belts' traction pushes (Newton), at most the friction's large-slip limit
    assert fp[late].mean() == pytest.approx(tr[late].mean(), rel=0.005)
    assert 0.85 * 0.7 * mg < fp[late].mean() < 0.7 * mg
    assert tw.posts.slots <= P.MAX_SLOTS and tw.posts.slot_of(world.posts.index(post)) is not None


# ------------------------------------------------------------------------------------------------ your own field
def test_on_a_png_heightmap_the_hull_follows_the_ground(tmp_path):
    cols, rows = 161, 41  # 40 m x 10 m, 0.25 m pixels
    i = np.arange(cols)
    x = -20.0 + 40.0 * i / (cols - 1)
    lev = np.round(30000 + 12000 * np.sin(2 * np.pi * x / 6.0)).astype(np.uint16)  # 6 m waves
    Image.fromarray(np.tile(lev, (rows, 1))).save(tmp_path / "waves.png")
    (tmp_path / "w.yaml").write_text("ground: {heightmap: {file: waves.png, size: [40, 10, 0.4]}}\n"
                                     "start: {x: -6.0, y: 0.0, yaw_deg: 0}\n")
    world = load_world(tmp_path / "w.yaml")
    tw = Twin(terrain=world)
    tw.advance(0.3)
    z_rest = tw.data.qpos[2] - ground_pose(world, tw.data.qpos[0], 0.0, 0.0)[0]
    tw.set_sprocket_speed(0.8 / SPROCKET_R, 0.8 / SPROCKET_R)
    hull, ground = [], []
    while tw.data.qpos[0] < 6.0 and tw.time < 30.0:
        tw.step()
        hull.append(tw.data.qpos[2])
        ground.append(ground_pose(world, tw.data.qpos[0], tw.data.qpos[1], tw.yaw())[0] + z_rest)
    hull, ground = np.array(hull), np.array(ground)
    print(f"\nPNG: the ground rises and falls {np.ptp(ground) * 1e3:.0f} mm under the robot; the hull "
          f"{np.ptp(hull) * 1e3:.0f} mm, at most {np.abs(hull - ground).max() * 1e3:.1f} mm off the ground's plane")
    assert np.ptp(ground) > 0.2  # the waves are under it (0.4 m range less the footprint's averaging)
    assert np.abs(hull - ground).max() < 0.1 * np.ptp(ground)


def _peak(world, half: float = 15.0, d: float = 0.1) -> tuple[float, float]:
    """Where the world's ground is highest: the top node of a grid of spacing *d*, refined by a paraboloid fitted
    to the 5 x 5 nodes around it."""
    xs = np.arange(-half, half, d)
    X, Y = np.meshgrid(xs, xs)
    z = world.z(X, Y)
    j, i = np.unravel_index(np.argmax(z), z.shape)
    sl = (slice(j - 2, j + 3), slice(i - 2, i + 3))
    u, v, w = (X[sl] - X[j, i]).ravel(), (Y[sl] - Y[j, i]).ravel(), z[sl].ravel()
    A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)
    c = np.linalg.lstsq(A, w, rcond=None)[0]
    du, dv = np.linalg.solve([[2 * c[3], c[4]], [c[4], 2 * c[5]]], [-c[1], -c[2]])
    return float(X[j, i] + du), float(Y[j, i] + dv)


def test_on_a_geotiff_dem_the_gnss_fix_lands_where_the_dem_says(tmp_path):
    from polibot_sim.terrain.world import with_start
    from dems import LAT0, LON0, utm32, write_dem
    e0, n0 = (float(v[0]) for v in utm32(LAT0, LON0))
    eh, nh = e0 + 7.3, n0 - 4.1  # a hill's top in UTM 32N, 0.3 m high, 2 m wide (sigma): where the DEM says it is
    write_dem(tmp_path / "dem.tif", 300, 300, 0.1,
              z=lambda E, N: 240.0 + 0.3 * np.exp(-((E - eh) ** 2 + (N - nh) ** 2) / 8.0))
    (tmp_path / "w.yaml").write_text("ground: {heightmap: {file: dem.tif}}\n")
    world = load_world(tmp_path / "w.yaml")
    xp, yp = _peak(world)  # where the world has the hill's top
    # the primary antenna (config sensors.gps_position: 0.25 m ahead of base_link) over it
    tw = Twin(terrain=with_start(world, xp - 0.25, yp, 0.0))
    tw.advance(0.5)
    fix = SensorSuite(tw, noise=False, origin=world.origin_geodetic).read_gnss()[0]
    fe, fn = (float(v[0]) for v in utm32(fix.latitude, fix.longitude))
    ant = tw.sensor("gps_pos")
    above = ant[2] - float(world.z(ant[0], ant[1]))  # the antenna's height above the ground under it
    off = math.hypot(fe - eh, fn - nh)
    drift = math.hypot(ant[0] - xp, ant[1] - yp)
    print(f"\nDEM: the fix lands {off * 1e3:.1f} mm from the hill's top in UTM (the antenna {drift * 1e3:.1f} mm "
          f"from it as the robot settled); fix altitude less the antenna's height {fix.altitude - above:.4f} m, "
          f"the DEM's top 240.3000 m")
    assert off < 0.1
    assert fix.altitude - above == pytest.approx(240.3, abs=0.01)
