"""The comparison as one MCAP file for Foxglove (``polibot-sim validate BAG --mcap FILE``).

Everything in one ENU frame (``map`` unless the bag profile's ``frames.world`` says otherwise; REP-105's
world-fixed frame, origin at the first valid fix, x east, y north):

=============================================  ======================================  =======================
topic                                          type                                    when
=============================================  ======================================  =======================
``/validation/measured/path``, ``.../simulated/path``   ``nav_msgs/Path``             once, at the first fix
``/validation/measured/pose``, ``.../simulated/pose``   ``geometry_msgs/PoseStamped`` every fix (antenna, heading)
``/validation/measured/fix``, ``.../simulated/fix``     ``sensor_msgs/NavSatFix``     every fix (map panel)
``/validation/position_error``                 ``std_msgs/Float64`` (m)                 every fix
``/validation/heading_error``                  ``std_msgs/Float64`` (deg, wrapped)     every fix
``/validation/phase``                          ``std_msgs/String``                     each manoeuvre segment start
``/validation/metrics``                        ``std_msgs/String`` (JSON)              once, at the first fix
=============================================  ======================================  =======================

The measured fixes are the bag's own (latitude, longitude, altitude); the simulated track is the simulated
antenna's ENU position taken back to WGS84 around the same origin.  Header stamps are the bag's times;
log times add the bag's clock offset, so the file lines up with the original recording.  Messages are
ROS 2 CDR with ``ros2msg`` schemas (the MCAP ``ros2`` profile), written with the ``mcap`` library and
rosbags' Jazzy typestore: Foxglove, ``ros2 bag`` and rosbags read it.  ``config/foxglove_layout.json`` is a
layout for it.  :func:`render_png` draws the same file's data with matplotlib.
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from ..common import atomic_write
from ..errors import UserError

PREFIX = "/validation"
TOPICS = {  # topic -> type
    f"{PREFIX}/measured/path": "nav_msgs/msg/Path", f"{PREFIX}/simulated/path": "nav_msgs/msg/Path",
    f"{PREFIX}/measured/pose": "geometry_msgs/msg/PoseStamped",
    f"{PREFIX}/simulated/pose": "geometry_msgs/msg/PoseStamped",
    f"{PREFIX}/measured/fix": "sensor_msgs/msg/NavSatFix", f"{PREFIX}/simulated/fix": "sensor_msgs/msg/NavSatFix",
    f"{PREFIX}/position_error": "std_msgs/msg/Float64", f"{PREFIX}/heading_error": "std_msgs/msg/Float64",
    f"{PREFIX}/phase": "std_msgs/msg/String", f"{PREFIX}/metrics": "std_msgs/msg/String",
}


class _Msgs:
    """Message builders on rosbags' Jazzy typestore."""

    def __init__(self, frame: str):
        from ..bags.reader import _typestore
        self.ts = _typestore()
        self.T = self.ts.types
        self.frame = frame

    def header(self, ns: int, frame: str | None = None):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=self.frame if frame is None else frame)

    def pose(self, ns: int, e: float, n: float, yaw: float):
        q = self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        p = self.T["geometry_msgs/msg/Point"](x=float(e), y=float(n), z=0.0)
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(ns),
                                                       pose=self.T["geometry_msgs/msg/Pose"](position=p, orientation=q))

    def fix(self, ns: int, lat: float, lon: float, alt: float, frame: str):
        status = self.T["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
        return self.T["sensor_msgs/msg/NavSatFix"](header=self.header(ns, frame), status=status, latitude=float(lat),
                                                   longitude=float(lon), altitude=float(alt),
                                                   position_covariance=np.zeros(9), position_covariance_type=0)


def _series(v) -> dict:
    """What the file holds, as arrays at the fixes (the validation's samples)."""
    t = np.asarray(v.t, dtype=float)
    psi_mea = np.interp(t, v.t_psi, v.psi_mea)
    psi_sim = np.interp(t, v.t_psi, v.psi_sim)
    if v.origin is None or v.llh_mea is None:
        raise UserError(f"{v.name}: the validation carries no geodetic origin (needed for the MCAP's fixes)")
    import pymap3d
    lat0, lon0, alt0 = v.origin
    lat_s, lon_s, alt_s = pymap3d.enu2geodetic(v.r_sim[:, 0], v.r_sim[:, 1], np.zeros(len(t)), lat0, lon0, alt0)
    return {"t": t, "r_mea": v.r_mea, "r_sim": v.r_sim, "psi_mea": psi_mea, "psi_sim": psi_sim,
            "llh_mea": np.asarray(v.llh_mea, dtype=float), "llh_sim": np.stack([lat_s, lon_s, alt_s], axis=1),
            "pos_err": v.residuals["pos_err"], "head_err_deg": v.residuals["head_err_deg"],
            "phases": np.asarray(v.phases)}


def write_mcap(path: str | Path, v, *, frame: str = "map", metrics: dict | None = None) -> Path:
    """Write validation *v* (:class:`~polibot_sim.validation.result.ValidationResult`) to the MCAP *path*,
    atomically (:func:`polibot_sim.common.atomic_write`: nothing is left on an error)."""
    from mcap.writer import CompressionType, Writer
    out = Path(path)
    if out.is_dir():
        raise UserError(f"--mcap {out}: is a folder; expected the name of the .mcap file to write")
    s = _series(v)
    m = _Msgs(frame)
    offset_ns = int(round(getattr(v, "clock_offset_s", 0.0) * 1e9))
    ns = np.round(s["t"] * 1e9).astype(np.int64)
    fh = io.BytesIO()  # the whole file in memory (a few MB), then written atomically
    w = Writer(fh, compression=CompressionType.ZSTD)
    w.start(profile="ros2", library="polibot_sim")
    chans = {}
    for topic, msgtype in TOPICS.items():
        sid = w.register_schema(msgtype, "ros2msg", m.ts.generate_msgdef(msgtype, ros_version=2)[0].encode())
        chans[topic] = (w.register_channel(topic, "cdr", sid), msgtype)

    def put(topic, t_ns, msg):
        cid, msgtype = chans[topic]
        w.add_message(cid, log_time=int(t_ns) + offset_ns, data=bytes(m.ts.serialize_cdr(msg, msgtype)),
                      publish_time=int(t_ns) + offset_ns)

    _write_messages(put, m, s, ns, metrics if metrics is not None else v.metrics)
    w.finish()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(out, fh.getvalue())
    except OSError as err:
        raise UserError(f"--mcap {out}: cannot write ({err.strerror or err})") from None
    return out


def _write_messages(put, m: _Msgs, s: dict, ns: np.ndarray, metrics: dict) -> None:
    """Every message in log-time order (paths and metrics first, then each fix's samples)."""
    T = m.T
    for who in ("measured", "simulated"):
        r, psi = s[f"r_{who[:3]}"], s[f"psi_{who[:3]}"]
        poses = [m.pose(int(k), r[i, 0], r[i, 1], psi[i]) for i, k in enumerate(ns)]
        put(f"{PREFIX}/{who}/path", ns[0], T["nav_msgs/msg/Path"](header=m.header(int(ns[0])), poses=poses))
    from .validate import json_safe
    keep = {k: x for k, x in metrics.items() if not isinstance(x, (list, dict)) or k == "phases"}
    put(f"{PREFIX}/metrics", ns[0], T["std_msgs/msg/String"](data=json.dumps(json_safe(keep), sort_keys=True)))
    ph = s["phases"]
    for i, k in enumerate(ns):
        if i == 0 or ph[i] != ph[i - 1]:
            put(f"{PREFIX}/phase", k, T["std_msgs/msg/String"](data=str(ph[i])))
        for who in ("measured", "simulated"):
            r, psi, llh = s[f"r_{who[:3]}"], s[f"psi_{who[:3]}"], s[f"llh_{who[:3]}"]
            put(f"{PREFIX}/{who}/pose", k, m.pose(int(k), r[i, 0], r[i, 1], psi[i]))
            put(f"{PREFIX}/{who}/fix", k, m.fix(int(k), *llh[i], frame=f"{who}_gps_link"))
        put(f"{PREFIX}/position_error", k, T["std_msgs/msg/Float64"](data=float(s["pos_err"][i])))
        put(f"{PREFIX}/heading_error", k, T["std_msgs/msg/Float64"](data=float(s["head_err_deg"][i])))


def read_mcap(path: str | Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log time ns, message)] of an MCAP written by :func:`write_mcap`, read with the ``mcap``
    library and decoded with rosbags' Jazzy typestore."""
    from mcap.reader import make_reader

    from ..bags.reader import _typestore
    ts = _typestore()
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, ts.deserialize_cdr(message.data, schema.name)))
    return out


def render_png(mcap_path: str | Path, png: str | Path) -> Path:
    """A picture of the MCAP's data (for where Foxglove cannot run): the two paths in ENU, and the position
    and heading errors against time over the manoeuvre phases."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = read_mcap(mcap_path)
    fig = plt.figure(figsize=(14, 7.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.3, 1])
    ax, ae, ah = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])
    for who, style in (("measured", "k-"), ("simulated", "C1--")):
        ps = d[f"{PREFIX}/{who}/path"][0][1].poses
        ax.plot([p.pose.position.x for p in ps], [p.pose.position.y for p in ps], style, label=who)
    frame = d[f"{PREFIX}/measured/path"][0][1].header.frame_id
    ax.set(xlabel="east (m)", ylabel="north (m)", title=f"paths ({frame}, origin first fix)", aspect="equal")
    ax.legend()
    t0 = d[f"{PREFIX}/position_error"][0][0]
    phase = d[f"{PREFIX}/phase"]
    t_end = (d[f"{PREFIX}/position_error"][-1][0] - t0) * 1e-9
    colours = {"straight": "#dddddd", "pivot": "#f4c7a1", "curve": "#b9d7ee", "stopped": "#f3e9a6"}
    for a, topic, label in ((ae, "position_error", "position error (m)"), (ah, "heading_error", "heading error (deg)")):
        ser = d[f"{PREFIX}/{topic}"]
        a.plot([(k - t0) * 1e-9 for k, _ in ser], [x.data for _, x in ser], "C3")
        for j, (k, msg) in enumerate(phase):
            k1 = (phase[j + 1][0] - t0) * 1e-9 if j + 1 < len(phase) else t_end
            a.axvspan((k - t0) * 1e-9, k1, color=colours.get(msg.data, "#eeeeee"), lw=0, zorder=0)
        a.set(xlabel="time (s)", ylabel=label, title=label.split(" (")[0] + " (bands: manoeuvre phases)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    ah.legend(handles, list(colours), loc="upper left", fontsize=8)
    m = json.loads(d[f"{PREFIX}/metrics"][0][1].data)
    fig.suptitle(f"E {m['E']:.2f} %, E_p {m['E_p']:.2f} %, E_psi {m['E_psi_deg']:.2f} deg "
                 f"(from {Path(mcap_path).name})")
    fig.tight_layout()
    out = Path(png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":  # python -m polibot_sim.validation.mcap_export FILE.mcap OUT.png
    import sys
    print(render_png(sys.argv[1], sys.argv[2]))
