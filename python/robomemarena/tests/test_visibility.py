"""visibility.py on a scene small enough to reason about: a camera looking along +x, a wall."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import visibility

SCENE = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" group="1"/>
    <body name="mount" pos="0 0 0.5">
      <geom name="housing" type="box" size="0.05 0.05 0.05" group="1"/>
      <camera name="eye" fovy="45" xyaxes="0 -1 0 0 0 1"/>
    </body>
    <geom name="wall" type="box" pos="1 0 0.5" size="0.05 0.3 0.2" group="1"/>
    <geom name="glass" type="box" pos="1 -0.35 0.5" size="0.05 0.04 0.2" group="1" rgba="1 1 1 0"/>
    <geom name="collision_only" type="box" pos="1 0 0.85" size="0.05 0.2 0.1" group="0"/>
    <body name="hidden" pos="2 0 0.5">
      <geom type="box" size="0.05 0.05 0.05" group="1"/>
    </body>
    <body name="open" pos="2 0.7 0.3">
      <geom type="box" size="0.05 0.05 0.05" group="1"/>
      <body name="open_lid" pos="0 0 0.06">
        <geom type="box" size="0.04 0.04 0.01" group="1"/>
      </body>
    </body>
    <body name="behind_glass" pos="2 -0.7 0.5">
      <geom type="box" size="0.05 0.05 0.05" group="1"/>
    </body>
    <body name="behind_collision_box" pos="2 0 1.1">
      <geom type="box" size="0.05 0.05 0.05" group="1"/>
    </body>
    <body name="behind_camera" pos="-2 0 0.5">
      <geom type="box" size="0.05 0.05 0.05" group="1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "eye")
    return model, data, camera


def seen(scene, body: str) -> bool:
    model, data, camera = scene
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    return visibility.visible(model, data, [camera], visibility.subtree_geoms(model, b))


def test_an_object_behind_a_box_is_not_visible(scene):
    assert not seen(scene, "hidden")


def test_an_object_in_the_open_is_visible(scene):
    # Its own lid lies between the camera and some of its points: its own geoms never occlude it.
    assert seen(scene, "open")


def test_the_objects_own_geoms_are_crossed_not_counted(scene):
    model, data, camera = scene
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "open")
    geoms = visibility.subtree_geoms(model, b)
    assert len(geoms) == 2  # the body's box and its child's lid
    centre = data.geom_xpos[geoms[0]]
    assert visibility.line_of_sight(model, data, camera, centre, set(geoms))
    # Without counting them as its own, the box's near face hides its own centre.
    assert not visibility.line_of_sight(model, data, camera, centre, set())


def test_what_the_cameras_do_not_draw_does_not_occlude(scene):
    model, data, camera = scene
    for point in ([2.0, -0.7, 0.5], [2.0, 0.0, 1.1]):  # both in view, each behind its wall
        assert visibility.in_view(model, data, camera, np.array(point), aspect=1.0)
    assert seen(scene, "behind_glass")  # rgba alpha 0: mj_ray skips it
    assert seen(scene, "behind_collision_box")  # group 0: robosuite's cameras hide collision meshes


def test_an_object_outside_the_field_of_view_is_not_visible(scene):
    assert not seen(scene, "behind_camera")
    model, data, camera = scene
    assert not visibility.in_view(model, data, camera, np.array([2.0, 1.5, 0.5]), aspect=1.0)
    assert visibility.in_view(model, data, camera, np.array([2.0, 0.7, 0.5]), aspect=1.0)


def test_an_object_without_rendered_geoms_is_never_visible(scene):
    model, data, camera = scene
    assert not visibility.visible(model, data, [camera], [])
