"""The interface's generated types (componentize-py's bindings of `hymes:program`), and the
methods the SDK adds to them: `Vec3.raised`, `Vec3.distance`, `Proprio.wrist_roll`, ...

`hymes build` generates the bindings (the `wit_world` package) for the interface version the
program asks for; 0.2.0 and 0.3.0 have the same records apart from `vlm-verdict.asked-at`, and
0.4.0 sends keypoints and the verification window as columns (`scene` reads both forms).
"""

import math

from componentize_py_types import Err  # noqa: F401 (re-exported)
from wit_world.imports import host as host  # noqa: F401
from wit_world.imports import types as wire

Vec3 = wire.Vec3
Proprio = wire.Proprio
Stage = wire.Stage
Constraint = wire.Constraint
Term = wire.Term
Verification = wire.Verification
Judgment = wire.Judgment
Level = host.Level

_sqrt = math.sqrt


def vec3(x, y, z):
    """A point or vector in the robot base frame, metres."""
    return Vec3(float(x), float(y), float(z))


def _raised(self, dz):
    """This point `dz` metres higher."""
    return Vec3(self.x, self.y, self.z + dz)


def _distance(self, other):
    """Euclidean distance, metres."""
    dx = self.x - other.x
    dy = self.y - other.y
    dz = self.z - other.z
    return _sqrt(dx * dx + dy * dy + dz * dz)


def _distance_xy(self, other):
    """Distance in the table plane (x, y), metres."""
    dx = self.x - other.x
    dy = self.y - other.y
    return _sqrt(dx * dx + dy * dy)


Vec3.raised = _raised
Vec3.distance = _distance
Vec3.distance_xy = _distance_xy

#: Index of the SO-101's wrist roll in `Proprio.joints_rad`.
WRIST_ROLL = 4

#: Gripper opening at or below which the jaw counts as shut (see skills.GRIPPER_SHUT).
GRIPPER_SHUT_DEFAULT = 0.3


def _wrist_roll(self):
    """The wrist roll joint, radians (0 when the arm reports fewer joints)."""
    joints = self.joints_rad
    return joints[WRIST_ROLL] if len(joints) > WRIST_ROLL else 0.0


Proprio.wrist_roll = _wrist_roll
