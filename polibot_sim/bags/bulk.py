"""Decoding a whole stream of same-layout CDR messages at once (numpy), with rosbags as the reference.

A field bag holds thousands of IMU and joint-state messages whose byte layout never changes: the same
frame_id, the same joint names, the same array lengths; only the numbers differ.  Deserialising them
one by one through rosbags costs about 40 us each, most of the offline validation's reading time.
This module reads the numbers of all of them in one numpy gather instead, without a CDR decoder of its
own: the layout is learnt from rosbags itself.

* :func:`learn_layout` takes one message decoded by rosbags, gives every numeric leaf (floats, stamp
  integers, float arrays) a distinct marker value, serialises that copy with rosbags and finds each
  marker's bytes: the byte offset of every numeric field.  The bytes that are not numbers (encapsulation
  header, string and sequence lengths, strings, padding) are the message's *skeleton*.  The layout is
  accepted only if reading the original message's bytes at those offsets gives back exactly the values
  rosbags decoded.
* :func:`gather` stacks the messages of the template's length, keeps those whose skeleton bytes equal the
  template's (the same strings and lengths, hence the same layout) and reads the requested fields of all
  of them at once.  Messages that differ in any way are left to the per-message path.
"""
from __future__ import annotations

import copy
import dataclasses
import struct

import numpy as np

from .reader import decode_errors

_F64 = 0x4123456700000000  # marker bit patterns: finite doubles / int32 values unlikely to occur by chance
_I32 = 0x6B6B0000


@dataclasses.dataclass
class Layout:
    length: int  # bytes of every message with this layout
    offsets: dict[str, tuple[int, str]]  # leaf path ('header.stamp.sec', 'position[1]') -> (offset, '<f8'/'<i4'/'<u4')
    skeleton: np.ndarray  # byte indices that are not numbers
    template: bytes


def _leaves(msg, prefix=""):
    """(path, kind) of every numeric leaf of a rosbags message object, in field order."""
    for f in dataclasses.fields(msg):
        if f.name == "__msgtype__":
            continue
        v = getattr(msg, f.name)
        p = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            yield from _leaves(v, p + ".")
        elif isinstance(v, bool):
            continue
        elif isinstance(v, float):
            yield p, "<f8"
        elif isinstance(v, int) and p.endswith(("stamp.sec", "stamp.nanosec")):
            yield p, "<i4" if p.endswith("sec") and not p.endswith("nanosec") else "<u4"
        elif isinstance(v, np.ndarray) and v.dtype == np.float64 and v.ndim == 1:
            for i in range(len(v)):
                yield f"{p}[{i}]", "<f8"


def _get(msg, path):
    obj = msg
    for part in path.split("."):
        if part.endswith("]"):
            name, i = part[:-1].split("[")
            return getattr(obj, name)[int(i)]
        obj = getattr(obj, part)
    return obj


def _set(msg, path, value):
    *head, last = path.split(".")
    obj = msg
    for part in head:
        obj = getattr(obj, part)
    if last.endswith("]"):
        name, i = last[:-1].split("[")
        getattr(obj, name)[int(i)] = value
    else:
        object.__setattr__(obj, last, value)


def learn_layout(data: bytes, msg, msgtype: str, typestore) -> Layout | None:
    """The layout of *data* (whose rosbags decoding is *msg*), or None when it cannot be learnt safely."""
    try:
        leaves = list(_leaves(msg))
        marked = copy.deepcopy(msg)
        pats = {}
        for k, (path, kind) in enumerate(leaves):
            if kind == "<f8":
                bits = _F64 + (k + 1) * 0x10001
                _set(marked, path, struct.unpack("<d", struct.pack("<Q", bits))[0])
                pats[path] = struct.pack("<Q", bits)
            else:
                _set(marked, path, _I32 + k + 1)
                pats[path] = struct.pack("<I", _I32 + k + 1)
        ser = bytes(typestore.serialize_cdr(marked, msgtype))
        if len(ser) != len(data):
            return None
        offsets, covered = {}, np.zeros(len(ser), dtype=bool)
        for path, kind in leaves:
            o = ser.find(pats[path])
            if o < 0 or ser.find(pats[path], o + 1) >= 0:
                return None  # not found, or not unique
            offsets[path] = (o, kind)
            covered[o:o + (8 if kind == "<f8" else 4)] = True
        # the original bytes at those offsets must give back what rosbags decoded, bit for bit
        for path, (o, kind) in offsets.items():
            got = np.frombuffer(data, dtype=kind, count=1, offset=o)[0]
            want = _get(msg, path)
            if np.asarray(got).tobytes() != np.asarray(want, dtype=kind).tobytes():
                return None
        return Layout(len(data), offsets, np.flatnonzero(~covered), bytes(data))
    except decode_errors():  # a message rosbags cannot write back as it read it: the per-message path reads it
        return None


def gather(layout: Layout, datas: list[bytes], fields: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, values): indices into *datas* of the messages that have *layout*, and their *fields*
    (paths from :attr:`Layout.offsets`) as float64 columns, shape (len(rows), len(fields))."""
    idx = np.fromiter((i for i, d in enumerate(datas) if len(d) == layout.length), dtype=np.int64)
    if len(idx) == 0:
        return idx, np.zeros((0, len(fields)))
    mat = np.frombuffer(b"".join(datas[i] for i in idx), dtype=np.uint8).reshape(len(idx), layout.length)
    tmpl = np.frombuffer(layout.template, dtype=np.uint8)[layout.skeleton]
    same = (mat[:, layout.skeleton] == tmpl).all(axis=1)
    idx, mat = idx[same], mat[same]
    out = np.empty((len(idx), len(fields)))
    for j, path in enumerate(fields):
        o, kind = layout.offsets[path]
        n = 8 if kind == "<f8" else 4
        out[:, j] = np.ascontiguousarray(mat[:, o:o + n]).view(kind)[:, 0]
    return idx, out
