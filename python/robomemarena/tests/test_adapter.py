"""What hymes_adapter.py sends: openpi's LIBERO state, and its bad input named."""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

if not os.environ.get("HYMES_ROBOMEMARENA_DIR"):
    pytest.skip("HYMES_ROBOMEMARENA_DIR is not set: the harness's policy_adapter is not on the path", allow_module_level=True)

import hymes_adapter  # noqa: E402


@pytest.mark.parametrize("rotvec", [[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [np.pi - 1e-3, 0.0, 0.0], [0.0, 2.0, -1.0]])
def test_the_orientation_is_sent_as_an_axis_angle(rotvec):
    quat = Rotation.from_rotvec(rotvec).as_quat()  # (x, y, z, w), robosuite's order
    if quat[3] < 0:
        quat = -quat
    np.testing.assert_allclose(hymes_adapter.quat_to_axis_angle(quat), rotvec, atol=1e-6)


def test_the_state_is_openpis_libero_state():
    obs = {
        "robot0_eef_pos": np.array([0.1, 0.2, 0.3], dtype=np.float32),
        "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
        "robot0_gripper_qpos": np.array([0.04, -0.04]),
    }
    state = hymes_adapter.libero_state(obs)
    assert state.dtype == np.float64 and state.shape == (8,)
    np.testing.assert_allclose(state, [0.1, 0.2, 0.3, 0, 0, 0, 0.04, -0.04], atol=1e-7)


def test_a_missing_observation_key_is_named():
    with pytest.raises(KeyError, match="robot0_gripper_qpos"):
        hymes_adapter.libero_state({"robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([0, 0, 0, 1.0])})


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"keypoints": "all"}, "keypoints='all': one of map, array, off"),
        ({"server": "http://127.0.0.1:8000"}, "want ws://HOST:PORT"),
        ({"server": "ws://127.0.0.1"}, "want ws://HOST:PORT"),
    ],
)
def test_bad_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        hymes_adapter.HymesAdapter(**kwargs)


def test_no_server_is_named():
    with pytest.raises(ConnectionError, match="no policy server at ws://127.0.0.1:9"):
        hymes_adapter.HymesAdapter(server="ws://127.0.0.1:9", connect_timeout_s=0.5)
