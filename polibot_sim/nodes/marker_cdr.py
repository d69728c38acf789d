"""``visualization_msgs/MarkerArray`` serialised with numpy, for ``Publisher.publish(bytes)``.

rclpy builds a message's sequence of ``geometry_msgs/Point`` one Python object at a time: a 13,000-triangle
TRIANGLE_LIST (39,000 points) costs about 0.5-1 s of the simulator's one thread to build and serialise, where its
bytes are one ``ndarray.tobytes()``.  This module writes the ROS 2 wire form (the rmw's CDR: the 4-byte
encapsulation header of little-endian plain CDR, then each field aligned to its own size counted from after the
header, strings with their length and a NUL, sequences with their length) of the markers the simulator
publishes, and ``test/nodes/test_terrain_display.py`` checks it byte for byte against rclpy's own
``serialize_message`` of the same markers.  Only the fields a :class:`MarkerSpec` carries vary; the texture, UV,
text and mesh-file fields are empty.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
ADD, DELETEALL = 0, 3
CYLINDER, LINE_LIST, TRIANGLE_LIST = 3, 5, 11


@dataclass(frozen=True)
class MarkerSpec:
    """One marker: what varies in the simulator's markers (the rest is empty)."""

    ns: str
    id: int
    type: int
    frame_id: str = "odom"
    stamp: tuple[int, int] = (0, 0)  # sec, nanosec
    action: int = ADD
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w (the message's order)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (n, 3)
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (0 or n, 4) RGBA
    frame_locked: bool = False


class _Writer:
    def __init__(self):
        self.parts: list[bytes] = [ENCAPSULATION]
        self.n = 0  # bytes after the encapsulation header

    def _put(self, data: bytes, align: int) -> None:
        pad = -self.n % align
        if pad:
            self.parts.append(b"\x00" * pad)
        self.parts.append(data)
        self.n += pad + len(data)

    def u32(self, v: int) -> None:
        self._put(struct.pack("<I", v), 4)

    def i32(self, v: int) -> None:
        self._put(struct.pack("<i", v), 4)

    def string(self, s: str) -> None:
        b = s.encode() + b"\x00"
        self.u32(len(b))
        self._put(b, 1)

    def boolean(self, v: bool) -> None:
        self._put(b"\x01" if v else b"\x00", 1)

    def f64(self, values) -> None:
        self._put(np.asarray(values, dtype="<f8").tobytes(), 8)

    def f32(self, values) -> None:
        self._put(np.asarray(values, dtype="<f4").tobytes(), 4)

    def block(self, arr: np.ndarray, dtype: str, align: int) -> None:
        """A sequence of fixed-size structs of one primitive type: its length, then its elements' bytes."""
        self.u32(len(arr))
        if len(arr):
            self._put(np.ascontiguousarray(arr, dtype=dtype).tobytes(), align)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def _marker(w: _Writer, m: MarkerSpec) -> None:
    w.i32(m.stamp[0])
    w.u32(m.stamp[1])
    w.string(m.frame_id)
    w.string(m.ns)
    w.i32(m.id)
    w.i32(m.type)
    w.i32(m.action)
    w.f64([*m.position, *m.orientation])
    w.f64(m.scale)
    w.f32(m.color)
    w.i32(0)  # lifetime: for ever
    w.u32(0)
    w.boolean(m.frame_locked)
    w.block(np.asarray(m.points).reshape(-1, 3), "<f8", 8)
    w.block(np.asarray(m.colors).reshape(-1, 4), "<f4", 4)
    w.string("")  # texture_resource
    w.i32(0)  # texture: sensor_msgs/CompressedImage (header stamp, frame_id, format, data)
    w.u32(0)
    w.string("")
    w.string("")
    w.u32(0)
    w.u32(0)  # uv_coordinates
    w.string("")  # text
    w.string("")  # mesh_resource
    w.string("")  # mesh_file.filename
    w.u32(0)  # mesh_file.data
    w.boolean(False)  # mesh_use_embedded_materials


def marker_array_cdr(markers) -> bytes:
    """The serialised ``visualization_msgs/MarkerArray`` of *markers* (MarkerSpec), as rmw publishes it."""
    w = _Writer()
    markers = list(markers)
    w.u32(len(markers))
    for m in markers:
        _marker(w, m)
    return w.bytes()
