"""Small facts and helpers used across the package, each written once: gravity, the sprocket joint names,
quaternion angles, angle wrapping and atomic file writes."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

#: m/s^2, the gravity of the twin's world (the MJCF ``<option gravity="0 0 -9.81">``) and of the field
#: generator's IMU; the validation takes it off the IMU's specific force.
G = 9.81

#: The two driven joints, left then right (interface.md's joint_states names).
SPROCKET_JOINTS = ("left_sprocket_joint", "right_sprocket_joint")


def wrap_angle(a):
    """Angle(s) in radians wrapped to the half-open interval (-pi, pi] (pi stays pi, -pi becomes pi).
    Scalars in, float out."""
    w = np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
    return float(w) if np.ndim(w) == 0 else w


def yaw_from_quat(q_wxyz):
    """Yaw (heading about ENU z, radians in (-pi, pi]) of quaternion(s) ordered ``(w, x, y, z)``.

    Accepts shape ``(4,)`` (returns a float) or ``(N, 4)`` (returns ``(N,)``). The quaternion need not be
    normalised.  It is the first angle of scipy's ``Rotation.as_euler("ZYX")`` (checked in the tests), written
    out so that a single sample costs no Rotation object.  ROS messages are ``(x, y, z, w)``: reorder first.
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion array must end in 4 components (w, x, y, z), got shape {q.shape}")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)
    return float(yaw) if yaw.ndim == 0 else yaw


def pitch_roll_from_quat(q_wxyz) -> np.ndarray:
    """(pitch, roll) in radians of quaternions ``(w, x, y, z)`` (Z-Y-X Euler angles), shape (N, 2)."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=float))
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    n = w * w + x * x + y * y + z * z
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x) / n, -1.0, 1.0))
    roll = np.arctan2(2.0 * (w * x + y * z), w * w - x * x - y * y + z * z)
    return np.stack([pitch, roll], axis=1)


def atomic_write(path, data: str | bytes, *, durable: bool = True) -> Path:
    """Write *data* to *path* so that a reader sees the old file or the whole new one, never a part.

    The data goes to a temporary file ``.<name>.<random>.tmp`` in the same folder (so the rename stays on one
    file system), is flushed and, when *durable*, fsynced, then renamed over *path*; on any error the
    temporary file is removed and the error raised.  Returns *path*.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w", **({} if isinstance(data, bytes)
                                                                         else {"encoding": "utf-8"})) as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path
