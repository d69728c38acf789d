"""validate --mcap: one MCAP of the comparison, read back with the mcap library and with rosbags."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.validation.mcap_export import PREFIX, TOPICS, read_mcap, render_png

ROOT = Path(__file__).resolve().parents[2]
ASPHALT = ROOT / "bags" / "asphalt_turns"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    out, js = d / "asphalt.mcap", d / "v.json"
    r = subprocess.run([sys.executable, "-m", "polibot_sim", "validate", str(ASPHALT), "--mcap", str(out),
                        "--json", str(js)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return out, json.loads(js.read_text())


def _ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def test_mcap_library_reads_every_topic_with_ros2_schemas(exported):
    from mcap.reader import make_reader
    path, m = exported
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
    chans = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert {t: s.name for t, s in chans.items()} == TOPICS
    assert all(s.encoding == "ros2msg" and s.data for s in chans.values())
    d = read_mcap(path)
    n = m["gps_samples"]  # one sample per fix the validation used
    for topic in ("measured/pose", "simulated/pose", "measured/fix", "simulated/fix", "position_error",
                  "heading_error"):
        assert len(d[f"{PREFIX}/{topic}"]) == n, topic
    for who in ("measured", "simulated"):
        (_, path_msg), = d[f"{PREFIX}/{who}/path"]
        assert path_msg.header.frame_id == "map" and len(path_msg.poses) == n
        assert all(p.header.frame_id == "map" for _, p in d[f"{PREFIX}/{who}/pose"])
    assert {x.data for _, x in d[f"{PREFIX}/phase"]} <= {"straight", "pivot", "curve", "stopped"}


def test_the_data_agree_with_the_bag_and_the_metrics(exported):
    path, m = exported
    d = read_mcap(path)
    # the measured track is the bag's own fixes, at their stamps
    fd = read_field_bag(ASPHALT)
    fixes = d[f"{PREFIX}/measured/fix"]
    t = np.array([_ns(x.header) for _, x in fixes]) * 1e-9
    i = np.searchsorted(fd.gps.t, t)
    np.testing.assert_allclose(fd.gps.t[i], t, atol=1e-9)
    np.testing.assert_array_equal([x.latitude for _, x in fixes], fd.gps.lat[i])
    np.testing.assert_array_equal([x.longitude for _, x in fixes], fd.gps.lon[i])
    # the position error series is the distance between the two poses, and its last value over the
    # measured path length is E (Eq. 12)
    pm = np.array([[p.pose.position.x, p.pose.position.y] for _, p in d[f"{PREFIX}/measured/pose"]])
    ps = np.array([[p.pose.position.x, p.pose.position.y] for _, p in d[f"{PREFIX}/simulated/pose"]])
    err = np.array([x.data for _, x in d[f"{PREFIX}/position_error"]])
    np.testing.assert_allclose(err, np.linalg.norm(pm - ps, axis=1), rtol=1e-12)
    assert 100 * err[-1] / m["d_mea_m"] == pytest.approx(m["E"], rel=1e-9)
    # the simulated fixes are the simulated antenna taken back to WGS84: forward again they give its ENU
    from polibot_sim.validation.metrics import geodetic_to_enu
    sf = d[f"{PREFIX}/simulated/fix"]
    first = fixes[0][1]
    enu = geodetic_to_enu(np.array([x.latitude for _, x in sf]), np.array([x.longitude for _, x in sf]),
                          np.array([x.altitude for _, x in sf]), (first.latitude, first.longitude, first.altitude))
    np.testing.assert_allclose(enu[:, :2], ps, atol=1e-6)  # a micrometre: a round trip through pymap3d
    metrics = json.loads(d[f"{PREFIX}/metrics"][0][1].data)
    assert metrics["E_p"] == pytest.approx(m["E_p"], rel=1e-12)


def test_rosbags_reads_the_same_file(exported):
    from rosbags.highlevel import AnyReader
    path, m = exported
    d = read_mcap(path)
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        counts = {}
        for conn, stamp, data in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == f"{PREFIX}/heading_error" and counts[conn.topic] == 1:
                first = reader.deserialize(data, conn.msgtype).data
    assert counts == {t: len(v) for t, v in d.items()}
    assert first == d[f"{PREFIX}/heading_error"][0][1].data


def test_the_shipped_foxglove_layout_shows_the_files_topics(exported):
    layout = json.loads((ROOT / "config" / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    used = set(panels["3D!polibot"]["topics"]) | set(panels["map!polibot"]["topicColors"])
    for key in ("Plot!polibot", "StateTransitions!polibot"):
        used |= {p["value"].rsplit(".", 1)[0] for p in panels[key]["paths"]}
    used.add(panels["RawMessages!polibot"]["topicPath"].rsplit(".", 1)[0])
    # the file's panels show the file's topics; the live scene's (3D!live, /gps/fix on the map) are the simulator's,
    # checked against the running node in test/nodes/test_terrain_display_node.py
    assert {t for t in used if t != "/gps/fix"} == set(TOPICS)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, none missing


def test_png_rendered_from_the_mcap(exported, tmp_path):
    png = render_png(exported[0], tmp_path / "c.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
