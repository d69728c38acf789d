"""Small facts and helpers used across the package, each written once: gravity, the sprocket joint names,
quaternion angles, angle wrapping and atomic file writes."""
from __future__ import annotations

import math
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


def rotate_xy(xy, a: float) -> np.ndarray:
    """A copy of the points *xy* ((N, 2+), the first two columns x, y) turned by *a* rad about the origin."""
    xy = np.asarray(xy, dtype=float)
    c, s_ = math.cos(a), math.sin(a)
    out = xy.copy()
    out[:, 0] = c * xy[:, 0] - s_ * xy[:, 1]
    out[:, 1] = s_ * xy[:, 0] + c * xy[:, 1]
    return out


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


_PENDING: set[str] = set()  # temporaries of writes under way (a worker told to end removes them)


def remove_pending_temporaries() -> None:
    """Remove the temporary files of the atomic writes under way (a process about to end at once)."""
    for tmp in list(_PENDING):
        try:
            os.unlink(tmp)
        except OSError:
            pass


def _refuse_special(path: Path) -> None:
    """An output that exists and is not a regular file (a device, a FIFO, a socket) is never replaced: the
    rename would put a regular file where the device node was."""
    import stat
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(21, "is a folder; expected a file name", str(path))
    if not stat.S_ISREG(mode):
        from .errors import UserError
        from .limits import special
        raise UserError(f"{path}: is {special(path) or 'not a regular file'}; an output must be a regular file "
                        "(or a new name)")


def _write_tmp(path: Path, data: str | bytes, durable: bool) -> str:
    _refuse_special(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    _PENDING.add(tmp)
    try:
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w", **({} if isinstance(data, bytes)
                                                                         else {"encoding": "utf-8"})) as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
    except BaseException as exc:
        _drop(tmp)
        if isinstance(exc, OSError) and not exc.filename:  # a full disk: name the file it was for
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    return tmp


def _drop(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass
    _PENDING.discard(tmp)


def atomic_write(path, data: str | bytes, *, durable: bool = True) -> Path:
    """Write *data* to *path* so that a reader sees the old file or the whole new one, never a part.

    The data goes to a temporary file ``.<name>.<random>.tmp`` in the same folder (so the rename stays on one
    file system), is flushed and, when *durable*, fsynced, then renamed over *path*; on any error the
    temporary file is removed and the error raised, an OSError naming *path* (a full disk).  A *path* that is
    a device, a FIFO or a socket is refused (UserError) and left as it is.  Returns *path*.
    """
    return atomic_write_many({path: data}, durable=durable)[0]


def atomic_write_many(files: dict, *, durable: bool = True) -> list[Path]:
    """:func:`atomic_write` of several files together: every temporary is written first, then each renamed in
    the order given, so a write that fails (a full disk) leaves none of the files changed.  Returns the paths."""
    done: list[tuple[Path, str]] = []
    try:
        for path, data in files.items():
            path = Path(path)
            done.append((path, _write_tmp(path, data, durable)))
        for path, tmp in done:
            _refuse_special(path)
            os.replace(tmp, path)
            _PENDING.discard(tmp)
    except BaseException:
        for _, tmp in done:
            if tmp in _PENDING:
                _drop(tmp)
        raise
    return [p for p, _ in done]
