"""Vine-row posts as MuJoCo collision geometry: a pool of static cylinders that follows the robot, and the hull's
bumper that they stop.

**The pool.** A whole field of posts in the model costs the collision every step even where the robot is nowhere
near: the shipped vineyard's 210 posts make a lane's drive cost 1.67-1.78 times as much as the same rows without
posts, the pool's 11 geoms 1.07-1.09 times (``python bench/posts_cost.py``, best of 3 and 5 rounds alternating, on
this loaded 2-core machine), and a larger field would cost more.  So the model holds :attr:`PostPool.slots` cylinders in
the world body (MJCF default class ``post``) and :meth:`PostPool.follow` puts the posts within
:data:`POOL_RADIUS` of base_link into them; it runs between two control periods once the robot has moved
:data:`POOL_MOVE` m since the last time, so every post within POOL_RADIUS - POOL_MOVE (2.5 m, beyond the hull's
reach of ~0.9 m) is in the model.  A slot whose post is still wanted keeps it (a post in contact never moves); the
free slots are parked far below the world.  The slot count is the most posts within 2 POOL_RADIUS of any post
(:func:`pool_slots`), which bounds the count within POOL_RADIUS of any point.

**The bumper.** The belt geoms' contacts are the ground's (the shear law takes every contact of a belt geom as
ground load), so the posts do not collide with them: posts have ``contype`` :data:`POST_BIT` and ``conaffinity``
0; a box on the hull (``bumper``, the robot's outline at the settled pose: the bounding box of its collision geoms
and hull in base_link's frame, from the belts' bottom to the hull's top) has ``contype`` 0 and ``conaffinity``
POST_BIT, and collides with posts only.  It has no mass and is only in a model whose world has posts, so every
other model is unchanged.  The contact is the robot's own (the ``shoe`` class' solref and solimp: Eqs. 9-10 mapped
by model.contact) with friction :data:`POST_FRICTION` (assumed: a painted hull on a wooden or steel post).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from ..errors import TerrainError
from .world_geoms import refit_world_tree

POST_BIT = 4  # contype of the posts, conaffinity of the bumper (the ground is 1, the robot 2)
POOL_RADIUS = 3.0  # m: posts within this of base_link are in the model
POOL_MOVE = 0.5  # m: base_link's travel between two updates of the pool
MAX_SLOTS = 64  # post geoms at most (a denser field is refused)
POST_SINK = 0.2  # m: a post's foot below the ground at its axis (no gap under it on a rough ground)
POST_FRICTION = 0.5  # assumed
PARK = (1.0e5, 1.0e5, -1.0e4)  # m: where a free slot waits
POST_RGBA = (0.45, 0.32, 0.2, 1.0)


def pool_slots(posts) -> int:
    """The pool's size for these posts: the most posts within 2 POOL_RADIUS of any one (>= the most within
    POOL_RADIUS of any point), at least 1."""
    if not posts:
        return 0
    from scipy.spatial import cKDTree
    xy = np.array([(p.x, p.y) for p in posts])
    n = int(np.max(cKDTree(xy).query_ball_point(xy, 2 * POOL_RADIUS, return_length=True)))
    if n > MAX_SLOTS:
        raise TerrainError(f"posts: {n} posts stand within {2 * POOL_RADIUS:g} m of one another; at most "
                           f"{MAX_SLOTS} (polibot_sim.model.posts.MAX_SLOTS): space them wider")
    return max(1, n)


def add_defaults(spec: mujoco.MjSpec, shoe) -> None:
    """The MJCF default classes ``post`` and ``bumper`` (*shoe*: the robot's contact class, for its solref and
    solimp)."""
    post = spec.add_default("post", spec.default)
    post.geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    post.geom.contype, post.geom.conaffinity, post.geom.condim = POST_BIT, 0, 3
    post.geom.friction = [POST_FRICTION, 0.005, 0.0001]
    post.geom.rgba = list(POST_RGBA)
    bumper = spec.add_default("bumper", spec.default)
    g = bumper.geom
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.contype, g.conaffinity, g.condim, g.mass, g.group = 0, POST_BIT, 3, 0.0, 3
    g.friction = [POST_FRICTION, 0.005, 0.0001]
    g.solref, g.solimp = list(shoe.geom.solref), list(shoe.geom.solimp)
    g.rgba = [0.9, 0.6, 0.1, 0.25]


def robot_box(m: mujoco.MjModel, qpos: np.ndarray, hull_body: int) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box (lo, hi) in the hull's frame of the robot's collision geoms (contype 2) and the hull's
    visual box, at *qpos*."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    R = d.xmat[hull_body].reshape(3, 3)
    p0 = d.xpos[hull_body]
    pts = []
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    hull_visual = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hull_visual")
    for g in range(m.ngeom):
        if m.geom_contype[g] != 2 and g != hull_visual:
            continue
        c, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        local = c + corners * half  # in the geom's frame
        world = d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T
        pts.append((world - p0) @ R)
    pts = np.concatenate(pts)
    return pts.min(axis=0), pts.max(axis=0)


def add_bumper(spec: mujoco.MjSpec, lo: np.ndarray, hi: np.ndarray) -> None:
    """The bumper box on the hull spanning *lo* .. *hi* (hull frame)."""
    hull = spec.body("hull")
    hull.add_geom(spec.find_default("bumper"), name="bumper", size=list((hi - lo) / 2), pos=list((hi + lo) / 2))


class PostPool:
    """The post geoms of a world's posts near the robot (module docstring)."""

    def __init__(self, world):
        self.world = world
        self.posts = world.posts
        self.slots = pool_slots(self.posts)
        xy = np.array([(p.x, p.y) for p in self.posts])
        from scipy.spatial import cKDTree
        self._tree = cKDTree(xy)
        foot = world.z(xy[:, 0], xy[:, 1])
        self._half = np.array([(p.height + POST_SINK) / 2 for p in self.posts])
        self._pos = np.stack([xy[:, 0], xy[:, 1], foot - POST_SINK + self._half], axis=1)
        self._radius = np.array([p.radius for p in self.posts])
        self.model = None
        self.slot_post = np.full(self.slots, -1)  # the post each slot holds (-1: parked)
        self._at = None
        self.updates = 0

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        cls = spec.find_default("post")
        for k in range(self.slots):
            spec.worldbody.add_geom(cls, name=f"post{k}", size=[0.05, 0.5, 0], pos=list(PARK))

    def attach(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.gids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"post{k}")
                              for k in range(self.slots)])
        model.geom_sameframe[self.gids] = 0  # their pos is read (they move)
        self.slot_post[:] = -1
        self._at = None

    def reset(self, x: float, y: float) -> None:
        """Empty the pool and fill it for base_link at (x, y)."""
        self.slot_post[:] = -1
        for k in range(self.slots):
            self._put(k, -1)
        self._at = None
        self.follow(x, y)
        refit_world_tree(self.model)

    def _put(self, k: int, post: int) -> None:
        m, g = self.model, self.gids[k]
        self.slot_post[k] = post
        if post < 0:
            m.geom_pos[g] = PARK
            return
        m.geom_pos[g] = self._pos[post]
        r, h = self._radius[post], self._half[post]
        m.geom_size[g, :2] = (r, h)
        m.geom_rbound[g] = math.hypot(r, h)
        m.geom_aabb[g, 3:] = (r, r, h)

    def follow(self, x: float, y: float) -> bool:
        """The posts within POOL_RADIUS of (x, y) into the slots, once base_link moved POOL_MOVE since the last
        time; True when it did."""
        if self._at is not None and math.hypot(x - self._at[0], y - self._at[1]) < POOL_MOVE:
            return False
        self._at = (x, y)
        want = set(self._tree.query_ball_point((x, y), POOL_RADIUS))
        held = set(int(p) for p in self.slot_post if p >= 0)
        new = sorted(want - held, key=lambda p: math.hypot(self._pos[p, 0] - x, self._pos[p, 1] - y))
        for k in range(self.slots):
            p = int(self.slot_post[k])
            if p >= 0 and p in want:
                continue
            self._put(k, new.pop(0) if new else -1)
        refit_world_tree(self.model)  # MuJoCo's midphase sees a moved world geom only through its refitted tree
        self.updates += 1
        return True

    def slot_of(self, post: int) -> int | None:
        """The slot (its geom: ``gids[slot]``) that holds *post* now, or None."""
        hit = np.flatnonzero(self.slot_post == post)
        return int(hit[0]) if hit.size else None
