"""Writing field bags: real rosbag2 bags (MCAP or SQLite3, CDR messages from the ROS 2 Jazzy typestore).

Timestamps: a message written at simulation time ``t`` (s) gets the header stamp ``t`` and the recording
time ``t`` in ns plus :data:`EPOCH_OFFSET_NS` (1 700 000 000 s, 2023-11-14T22:13:20Z), so that tools which
show recording times as dates (``ros2 bag info``, Foxglove) show a plausible one.  The offset is stored in
the bag's custom_data as ``polibot_sim.epoch_offset_ns``; :func:`polibot_sim.bags.read_field_bag` maps
the recording times back onto the header stamps (and the ``replay`` node subtracts it for /clock).
With ``terrain=`` the ground of the run goes there too (``polibot_sim.terrain``, and its parameters as JSON in
``polibot_sim.terrain_params``): the validation simulates the run on it (:func:`polibot_sim.bags.terrain_of`).

Atomic: the bag is written into a temporary sibling directory (``.<name>.<random>.tmp``) and renamed
into place only when the ``with`` block ends without an exception; on an exception nothing is left.

MCAP chunks are zstd-compressed by default (``compress=False`` to turn off), which ROS 2's MCAP plugin
and rosbags read; SQLite3 bags are written uncompressed.

    with FieldBagWriter("runs/straight", storage="mcap") as w:
        w.imu(t, (1, 0, 0, 0), gyro, acc)
        w.fix("/gps/fix", t, lat, lon, alt)
        w.joint_state(t, ["left_sprocket_joint", "right_sprocket_joint"], pos, vel, eff)
        w.float_array("/motors/current", t, [i_left, i_right])
"""
from __future__ import annotations

import json
import math
import os
import shutil
import sqlite3
import tempfile
from pathlib import Path

import numpy as np

from .reader import TERRAIN_KEY, TERRAIN_PARAMS_KEY, BagError, _typestore

EPOCH_OFFSET_NS = 1_700_000_000 * 1_000_000_000
FRAMES = {"/gps/fix": "gps_link", "/gps/aux/fix": "gps_aux_link"}


def _cov9(c) -> np.ndarray:
    """A 3x3 covariance (row-major, 9 floats) from None (zeros: unknown), a scalar variance (diagonal;
    -1 = the ROS 'not provided' marker in the first element), a 3-vector (diagonal) or 9 values."""
    if c is None:
        return np.zeros(9)
    a = np.asarray(c, dtype=np.float64).ravel()
    if a.size == 1:
        if a[0] == -1.0:
            return np.array([-1.0] + [0.0] * 8)
        return np.diag(np.repeat(a, 3)).ravel()
    if a.size == 3:
        return np.diag(a).ravel()
    if a.size == 9:
        return a.copy()
    raise ValueError(f"a covariance needs 1, 3 or 9 values, got {a.size}")


class FieldBagWriter:
    """A rosbag2 bag of POLIBOT's topics, written atomically (see the module docstring).

    *storage*: "mcap" or "sqlite3".  *overwrite*: replace an existing bag at *path* (else that is a
    :class:`BagError`).  Use as a context manager, or call :meth:`open` and :meth:`close` (:meth:`abort`
    to throw the bag away).
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, compress: bool = True, overwrite: bool = False,
                 epoch_offset_ns: int = EPOCH_OFFSET_NS, terrain: str | None = None,
                 terrain_params: dict | None = None):
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        self.compress = compress and storage == "mcap"
        self.overwrite = overwrite
        self.epoch_offset_ns = int(epoch_offset_ns)
        self.custom_data = {"polibot_sim.epoch_offset_ns": str(self.epoch_offset_ns)}
        if terrain is not None:  # the ground the run was on, a fact the validation reads (polibot_sim.terrain)
            self.custom_data[TERRAIN_KEY] = str(terrain)
            self.custom_data[TERRAIN_PARAMS_KEY] = json.dumps(terrain_params or {}, sort_keys=True)
        self.typestore = _typestore()
        self.counts: dict[str, int] = {}
        self._writer = None
        self._tmpdir: Path | None = None
        self._conns: dict[str, tuple[str, object]] = {}
        self.T = self.typestore.types  # message classes by type name, for :meth:`write`

    # -- life cycle ----------------------------------------------------------------------------------
    def open(self) -> "FieldBagWriter":
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
        if self.path.exists() and not self.overwrite:
            raise BagError(f"{self.path}: exists already (pass overwrite=True to replace it)")
        parent = self.path.parent
        parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=parent))
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self._tmpdir / self.path.name, version=9, storage_plugin=plugin)
        if self.compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        return self

    def close(self) -> Path:
        """Finish the bag and move it into place; returns its path."""
        if self._writer is None:
            raise BagError(f"{self.path}: the bag writer is not open")
        writer, self._writer = self._writer, None
        try:
            writer.close()
            staged = self._tmpdir / self.path.name
            if self.path.exists():  # overwrite: move the old one aside first, drop it after
                old = self._tmpdir / (self.path.name + ".old")
                os.replace(self.path, old)
            os.replace(staged, self.path)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None
        return self.path

    def abort(self) -> None:
        """Throw the bag away: nothing is left at *path* or beside it."""
        writer, self._writer = self._writer, None
        if writer is not None:
            from rosbags.rosbag2 import WriterError
            try:
                writer.abort()
            except (WriterError, OSError, sqlite3.Error):  # aborting must not mask the first error
                pass
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None

    def __enter__(self) -> "FieldBagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    # -- stamps --------------------------------------------------------------------------------------
    @staticmethod
    def _ns(t: float) -> int:
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"a bag time must be finite and >= 0 s, got {t}")
        return int(round(t * 1e9))

    def stamp(self, t: float):
        """builtin_interfaces/Time for simulation time *t* (s)."""
        ns = self._ns(t)
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(self, t: float, frame: str = ""):
        return self.T["std_msgs/msg/Header"](stamp=self.stamp(t), frame_id=frame)

    # -- writing -------------------------------------------------------------------------------------
    def write(self, topic: str, msgtype: str, t: float, msg, *, t_record: float | None = None) -> None:
        """Write *msg* (a typestore message of *msgtype*, or its CDR bytes) on *topic*, recorded at *t*
        (or *t_record*) seconds plus the epoch offset.  Header stamps are the caller's."""
        if self._writer is None:
            raise BagError(f"{self.path}: the bag writer is not open (use it as a context manager)")
        conn = self._conns.get(topic)
        if conn is None:
            c = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            conn = self._conns[topic] = (msgtype, c)
        elif conn[0] != msgtype:
            raise ValueError(f"{topic} was written as {conn[0]}, not {msgtype}")
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else self.typestore.serialize_cdr(msg, msgtype)
        self._writer.write(conn[1], self._ns(t if t_record is None else t_record) + self.epoch_offset_ns, bytes(data))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _vec3(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def imu(self, t, quat_wxyz, gyro, acc, frame: str = "imu_link", cov=(None, None, None), *,
            topic: str = "/imu/data", t_record: float | None = None) -> None:
        """sensor_msgs/Imu: orientation (w, x, y, z), angular velocity rad/s, linear acceleration m/s².
        *cov*: (orientation, angular velocity, linear acceleration) covariances, each as :func:`_cov9`."""
        w, x, y, z = (float(q) for q in quat_wxyz)
        co, cg, ca = cov
        msg = self.T["sensor_msgs/msg/Imu"](
            header=self.header(t, frame),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            orientation_covariance=_cov9(co),
            angular_velocity=self._vec3(gyro), angular_velocity_covariance=_cov9(cg),
            linear_acceleration=self._vec3(acc), linear_acceleration_covariance=_cov9(ca))
        self.write(topic, "sensor_msgs/msg/Imu", t, msg, t_record=t_record)

    def fix(self, topic: str, t, lat, lon, alt, status: int = 0, frame: str | None = None, cov=None, *,
            service: int = 1, t_record: float | None = None) -> None:
        """sensor_msgs/NavSatFix (status 0 = fix, -1 = no fix; service 1 = GPS).  *frame* defaults to
        gps_link for /gps/fix and gps_aux_link for /gps/aux/fix; *cov* (as :func:`_cov9`, m²) makes the
        covariance type DIAGONAL_KNOWN (or KNOWN for 9 values), else UNKNOWN."""
        frame = FRAMES.get(topic, "gps_link") if frame is None else frame
        ctype = 0 if cov is None else (3 if np.asarray(cov).size == 9 else 2)
        msg = self.T["sensor_msgs/msg/NavSatFix"](
            header=self.header(t, frame),
            status=self.T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=int(service)),
            latitude=float(lat), longitude=float(lon), altitude=float(alt),
            position_covariance=_cov9(cov), position_covariance_type=ctype)
        self.write(topic, "sensor_msgs/msg/NavSatFix", t, msg, t_record=t_record)

    def joint_state(self, t, names, pos, vel=(), eff=(), *, topic: str = "/joint_states", frame: str = "",
                    t_record: float | None = None) -> None:
        """sensor_msgs/JointState; *vel* and *eff* may be empty (the message allows it)."""
        msg = self.T["sensor_msgs/msg/JointState"](
            header=self.header(t, frame), name=[str(n) for n in names],
            position=np.asarray(pos, dtype=np.float64).ravel(), velocity=np.asarray(vel, dtype=np.float64).ravel(),
            effort=np.asarray(eff, dtype=np.float64).ravel())
        self.write(topic, "sensor_msgs/msg/JointState", t, msg, t_record=t_record)

    def float_array(self, topic: str, t, data, *, t_record: float | None = None) -> None:
        """std_msgs/Float32MultiArray with an empty layout (no header: the recording time carries t)."""
        msg = self.T["std_msgs/msg/Float32MultiArray"](
            layout=self.T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
            data=np.asarray(data, dtype=np.float32).ravel())
        self.write(topic, "std_msgs/msg/Float32MultiArray", t, msg, t_record=t_record)

    def battery(self, t, voltage, current, *, topic: str = "/battery", frame: str = "",
                t_record: float | None = None) -> None:
        """sensor_msgs/BatteryState: voltage V, current A (negative = discharging, as in the message
        definition; the caller's sign is kept); unmeasured fields NaN, as the message asks."""
        nan = math.nan
        msg = self.T["sensor_msgs/msg/BatteryState"](
            header=self.header(t, frame), voltage=float(voltage), temperature=nan, current=float(current),
            charge=nan, capacity=nan, design_capacity=nan, percentage=nan,
            power_supply_status=0, power_supply_health=0, power_supply_technology=0, present=True,
            cell_voltage=np.zeros(0, dtype=np.float32), cell_temperature=np.zeros(0, dtype=np.float32),
            location="", serial_number="")
        self.write(topic, "sensor_msgs/msg/BatteryState", t, msg, t_record=t_record)

    def twist(self, t, v, w, *, topic: str = "/cmd_vel", stamped: bool = False, frame: str = "base_link",
              t_record: float | None = None) -> None:
        """geometry_msgs/Twist (linear.x = v, angular.z = w), or TwistStamped when *stamped*."""
        tw = self.T["geometry_msgs/msg/Twist"](linear=self._vec3((v, 0, 0)), angular=self._vec3((0, 0, w)))
        if stamped:
            msg = self.T["geometry_msgs/msg/TwistStamped"](header=self.header(t, frame), twist=tw)
            self.write(topic, "geometry_msgs/msg/TwistStamped", t, msg, t_record=t_record)
        else:
            self.write(topic, "geometry_msgs/msg/Twist", t, tw, t_record=t_record)
