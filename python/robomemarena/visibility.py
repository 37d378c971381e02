"""Which objects a camera can see, by MuJoCo ray casts (no rendering).

A simulated detector's gate: an object counts as in view of a camera when at least one of a few
points of it lies inside the camera's field of view and no geometry other than the object's own
lies between the camera and that point (`mujoco.mj_ray` against the scene, crossing the object's
own surfaces, skipping the body the camera is mounted on). Only the geom groups robosuite's
cameras render are cast against (1 and 2: visual meshes; group 0, the collision meshes, is hidden
from its cameras), and `mj_ray` itself skips geoms that are fully transparent.

The points of an object: each of its geoms' centres and the corners of each geom's bounding box
pulled halfway toward its centre (inside the geom for a box, near its surface for a mesh), at most
`MAX_POINTS` of them, spread evenly.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import mujoco
import numpy as np

# The geom groups robosuite's offscreen cameras draw (robosuite/environments/base.py sets
# vopt.geomgroup[0] = render_collision_mesh (False), [1] = render_visual_mesh (True); [2] stays on).
RENDERED_GROUPS = np.array([0, 1, 1, 0, 0, 0], dtype=np.uint8)
MAX_POINTS = 27
_SHRINK = 0.5
_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)


def raw(sim) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The mujoco model and data under robosuite's `MjSim` (`sim.model._model`, `sim.data._data`)."""
    model = getattr(sim.model, "_model", sim.model)
    data = getattr(sim.data, "_data", sim.data)
    if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
        raise TypeError(f"{type(sim).__name__} holds no mujoco.MjModel and MjData ({type(model)}, {type(data)})")
    return model, data


def subtree_geoms(model: mujoco.MjModel, body: int, groups: np.ndarray = RENDERED_GROUPS) -> list[int]:
    """The geoms of `body` and of every body below it, in the rendered groups."""
    below = {body}
    for b in range(body + 1, model.nbody):  # a parent's id is always smaller than its child's
        if int(model.body_parentid[b]) in below:
            below.add(b)
    return [
        g
        for g in range(model.ngeom)
        if int(model.geom_bodyid[g]) in below and groups[min(int(model.geom_group[g]), 5)]
    ]


def object_points(model: mujoco.MjModel, data: mujoco.MjData, geoms: Sequence[int]) -> np.ndarray:
    """World points of an object (K, 3): geom centres, then their bounding boxes' inner corners."""
    centres, corners = [], []
    for g in geoms:
        pos = data.geom_xpos[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        aabb = model.geom_aabb[g]
        centres.append(pos + rot @ aabb[:3])
        local = aabb[:3] + _SHRINK * _CORNERS * aabb[3:]
        corners.extend(pos + local @ rot.T)
    points = np.array(centres + corners, dtype=np.float64).reshape(-1, 3)
    if len(points) > MAX_POINTS:
        keep = np.unique(np.linspace(0, len(points) - 1, MAX_POINTS).round().astype(int))
        points = points[keep]
    return points


def in_view(model: mujoco.MjModel, data: mujoco.MjData, camera: int, point: np.ndarray, aspect: float) -> bool:
    """Whether `point` lies in front of `camera` inside its field of view (width / height = aspect)."""
    local = data.cam_xmat[camera].reshape(3, 3).T @ (point - data.cam_xpos[camera])
    depth = -local[2]  # MuJoCo cameras look along their -z axis, y up
    if depth <= 1e-6:
        return False
    half = math.tan(math.radians(float(model.cam_fovy[camera])) / 2.0)
    return abs(local[1]) <= half * depth and abs(local[0]) <= half * aspect * depth


def line_of_sight(
    model: mujoco.MjModel, data: mujoco.MjData, camera: int, point: np.ndarray, own: set[int], max_crossings: int = 32
) -> bool:
    """Whether no geom but the object's own (`own`) lies between `camera` and `point`."""
    start = np.array(data.cam_xpos[camera], dtype=np.float64)
    ray = np.asarray(point, dtype=np.float64) - start
    distance = float(np.linalg.norm(ray))
    if distance < 1e-9:
        return True
    direction = ray / distance
    mount = int(model.cam_bodyid[camera])
    hit = np.zeros(1, dtype=np.int32)
    travelled = 0.0
    for _ in range(max_crossings):
        origin = start + travelled * direction
        d = mujoco.mj_ray(model, data, origin, direction, RENDERED_GROUPS, 1, mount, hit)
        if d < 0 or travelled + d >= distance:
            return True
        if int(hit[0]) not in own:
            return False
        travelled += d + 1e-5  # step through the object's own surface
    return False


def visible(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cameras: Iterable[int],
    geoms: Sequence[int],
    aspect: float = 1.0,
) -> bool:
    """Whether any camera of `cameras` sees any point of the object made of `geoms`."""
    if not geoms:
        return False
    own = set(int(g) for g in geoms)
    points = object_points(model, data, geoms)
    for camera in cameras:
        for point in points:
            if in_view(model, data, camera, point, aspect) and line_of_sight(model, data, camera, point, own):
                return True
    return False
