"""Moving the world body's geoms at run time (a re-centred height field, the post pool), with MuJoCo still seeing
them.

MuJoCo's midphase keeps a bounding-volume tree per body (``model.bvh_aabb``, in the body's frame), built at compile
time from the geoms where they were.  A world geom moved through ``model.geom_pos`` is drawn and collided at its new
place only if the tree is refitted: otherwise the midphase prunes it by its old box and nothing touches it (here: a
box moved under a falling ball let the ball fall through; with the tree refitted, or with the midphase off, the
ball rests on it).  :func:`refit_world_tree` recomputes the world body's boxes bottom-up from the geoms' current
``geom_pos``, ``geom_quat`` and ``geom_aabb``: call it after moving world geoms (a few microseconds a node).
"""
from __future__ import annotations

import mujoco
import numpy as np


def _leaf_box(m: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[g])
    R = R.reshape(3, 3)
    c = m.geom_pos[g] + R @ m.geom_aabb[g, :3]
    h = np.abs(R) @ m.geom_aabb[g, 3:]
    return c - h, c + h


def refit_world_tree(m: mujoco.MjModel) -> None:
    """Refit the world body's bounding-volume tree to its geoms' current places (see the module docstring)."""
    adr, num = int(m.body_bvhadr[0]), int(m.body_bvhnum[0])
    if num <= 0:
        return
    lo = np.zeros((num, 3))
    hi = np.zeros((num, 3))
    # children have larger indices than their parent (the tree is stored depth-first): refit from the last node up
    for i in range(num - 1, -1, -1):
        node = adr + i
        g = int(m.bvh_nodeid[node])
        if g >= 0:
            lo[i], hi[i] = _leaf_box(m, g)
        else:
            kids = [int(c) for c in m.bvh_child[node] if c >= 0]
            lo[i] = np.min([lo[c] for c in kids], axis=0)
            hi[i] = np.max([hi[c] for c in kids], axis=0)
        m.bvh_aabb[node, :3] = (lo[i] + hi[i]) / 2
        m.bvh_aabb[node, 3:] = (hi[i] - lo[i]) / 2
