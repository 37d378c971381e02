"""What a program sees, put back together. The interface sends keypoint names once
(`sync.names`); 0.4.0 sends each call's keypoints as columns (positions as x, y, z in turn, then
visibility and confidence) and the verification window's proprioception likewise. `Observation`
and `Evidence` pair them with the names on demand: looking a keypoint up by name costs a dict
lookup, and a point is built only when the program reads it (componentize-py builds a dataclass
for every record a call carries, some 7,000 instructions each: 0.3.0's 35 records an observation
were most of a call's cost). 0.2.0 and 0.3.0's records are turned into the same columns.
"""

import math
import struct

from ._wire import GRIPPER_SHUT_DEFAULT, WRIST_ROLL, Proprio, Vec3

_sqrt = math.sqrt
_unpack = struct.unpack


def f64s(data):
    """0.4.0's column of little-endian f64s as a tuple of floats (one C call)."""
    return _unpack(f"<{len(data) >> 3}d", data)


def f32s(data):
    """0.4.0's column of little-endian f32s as a tuple of floats."""
    return _unpack(f"<{len(data) >> 2}f", data)


class Keypoint:
    """A named scene point as perception grounded it."""

    __slots__ = ("name", "position", "visible", "confidence")

    def __init__(self, name, position, visible, confidence):
        self.name = name
        self.position = position
        self.visible = visible
        self.confidence = confidence

    def __repr__(self):
        return (
            f"Keypoint(name={self.name!r}, position={self.position!r}, "
            f"visible={self.visible!r}, confidence={self.confidence!r})"
        )

    def __eq__(self, other):
        return isinstance(other, Keypoint) and (
            self.name,
            self.position,
            self.visible,
            self.confidence,
        ) == (other.name, other.position, other.visible, other.confidence)


def _record_columns(keypoints):
    """0.2.0 and 0.3.0's list of `sighting` records as 0.4.0's columns, decoded."""
    positions = []
    for k in keypoints:
        q = k.position
        positions += (q.x, q.y, q.z)
    return positions, [k.visible for k in keypoints], [k.confidence for k in keypoints]


class _Named:
    """Keypoints by name over the call's columns and the scene's names. 0.4.0's position and
    confidence columns are decoded at their first read (`visible` is read as it came: bytes, 1
    seen, 0 not); 0.2.0 and 0.3.0's records are turned into the same columns."""

    __slots__ = ("_raw", "_positions", "_visible", "_confidence", "_names", "_index")

    def _columns(self, sightings):
        if isinstance(sightings, list):
            self._positions, self._visible, self._confidence = _record_columns(sightings)
            self._raw = None
        else:
            self._raw = sightings
            self._positions = None
            self._visible = sightings.visible
            self._confidence = None

    def _decoded(self):
        self._positions = p = f64s(self._raw.positions)
        return p

    def _confidences(self):
        c = self._confidence
        if c is None:
            self._confidence = c = f32s(self._raw.confidence)
        return c

    def _point(self, i):
        p = self._positions
        if p is None:
            p = self._decoded()
        j = 3 * i
        return Vec3(p[j], p[j + 1], p[j + 2])

    def keypoint(self, name):
        """The keypoint `name`, or None when perception has not reported it."""
        i = self._index.get(name)
        if i is None:
            return None
        return Keypoint(
            self._names[i], self._point(i), self._visible[i] != 0, self._confidences()[i]
        )

    def position(self, name):
        """Where perception puts `name` (its last known position when hidden), or None."""
        i = self._index.get(name)
        return None if i is None else self._point(i)

    def sees(self, name):
        """Whether perception sees `name` now."""
        i = self._index.get(name)
        return i is not None and self._visible[i] != 0

    def names(self):
        """The scene's keypoint names, in perception's order."""
        return self._names

    @property
    def keypoints(self):
        """Every keypoint, in perception's order."""
        c = self._confidences()
        return [
            Keypoint(n, self._point(i), self._visible[i] != 0, c[i])
            for i, n in enumerate(self._names)
        ]


class Observation(_Named):
    """What the program sees at a control step (o_t): `step`, `time_s`, `proprio`, `cue`, and the
    keypoints by name (`keypoint`, `position`, `sees`, `keypoints`)."""

    __slots__ = ("step", "time_s", "proprio", "cue")

    def __init__(self, step, time_s, proprio, sightings, names, index, cue=None):
        self.step = step
        self.time_s = time_s
        self.proprio = proprio
        self.cue = cue
        self._columns(sightings)
        self._names = names
        self._index = index

    def gripping(self, obj, radius_m, shut=GRIPPER_SHUT_DEFAULT):
        """The jaw is shut (at or below `shut`) with `obj` visible within `radius_m` of the end
        effector."""
        p = self.proprio
        if p.gripper > shut:
            return False
        i = self._index.get(obj)
        if i is None:
            return False
        return self._visible[i] != 0 and self._point(i).distance(p.ee_position) <= radius_m


def _column(slot, field, doc):
    """A `Window` column: 0.4.0's bytes decoded at the first read, kept in `slot`."""

    def read(self):
        c = getattr(self, slot)
        if c is None:
            c = f64s(getattr(self._raw, field))
            setattr(self, slot, c)
        return c

    return property(read, doc=doc)


class Window:
    """The verification window's proprioception, oldest first: a sequence of `Proprio` (built
    when read: `window[-1]`, `for p in window`), over the interface's columns, decoded to tuples
    of floats at their first read: `gripper` (one opening per instant), `ee_positions` (x, y, z
    in turn), `joints_rad` (`joints` per instant). `ee(j)`, `wrist_roll(j)` and `all_within`
    read the columns without building records."""

    __slots__ = ("joints", "_n", "_raw", "_joints_rad", "_ee", "_gripper")

    def __init__(self, joints, joints_rad, ee_positions, gripper):
        self.joints = joints
        self._n = len(gripper)
        self._raw = None
        self._joints_rad = joints_rad
        self._ee = ee_positions
        self._gripper = gripper

    @classmethod
    def of(cls, proprio):
        """0.4.0's `proprio-window` (decoded when read); 0.2.0 and 0.3.0's list of `proprio`
        records as columns."""
        if not isinstance(proprio, list):
            w = cls.__new__(cls)
            w.joints = proprio.joints
            w._n = len(proprio.gripper) >> 3
            w._raw = proprio
            w._joints_rad = w._ee = w._gripper = None
            return w
        joints = max((len(p.joints_rad) for p in proprio), default=0)
        joints_rad = []
        ee = []
        for p in proprio:
            q = p.joints_rad
            joints_rad += q[:joints]
            joints_rad += [0.0] * (joints - len(q))
            e = p.ee_position
            ee += (e.x, e.y, e.z)
        return cls(joints, joints_rad, ee, [p.gripper for p in proprio])

    joints_rad = _column("_joints_rad", "joints_rad", "Joint positions of each instant in turn.")
    ee_positions = _column("_ee", "ee_positions", "End effector x, y, z of each instant in turn.")
    gripper = _column("_gripper", "gripper", "Gripper opening of each instant.")

    def __len__(self):
        return self._n

    def __bool__(self):
        return self._n > 0

    def _at(self, j):
        n = self._n
        if j < 0:
            j += n
        if not 0 <= j < n:
            raise IndexError("window index out of range")
        return j

    def __getitem__(self, j):
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(self._n))]
        j = self._at(j)
        n = self.joints
        return Proprio(list(self.joints_rad[j * n : (j + 1) * n]), self.ee(j), self.gripper[j])

    def __iter__(self):
        for j in range(self._n):
            yield self[j]

    def __repr__(self):
        return f"Window({list(self)!r})"

    def ee(self, j):
        """The end effector at instant `j` (negative counts from the latest)."""
        j = 3 * self._at(j)
        e = self.ee_positions
        return Vec3(e[j], e[j + 1], e[j + 2])

    def wrist_roll(self, j):
        """The wrist roll at instant `j`, radians (0 when the arm reports fewer joints)."""
        j = self._at(j)
        return self.joints_rad[j * self.joints + WRIST_ROLL] if self.joints > WRIST_ROLL else 0.0

    def all_within(self, point, radius_m):
        """Every instant (of a non-empty window) has the end effector within `radius_m` of
        `point` (`Vec3.distance` arithmetic, no records built)."""
        e = self.ee_positions
        if not e:
            return False
        x, y, z = point.x, point.y, point.z
        for j in range(0, len(e), 3):
            dx = e[j] - x
            dy = e[j + 1] - y
            dz = e[j + 2] - z
            if _sqrt(dx * dx + dy * dy + dz * dz) > radius_m:
                return False
        return True


class Evidence(_Named):
    """What `verify` judges from (the verification window W_t): `step`, `proprio` (a `Window`,
    oldest first), `chunks`, `vlm` and the latest keypoints by name."""

    __slots__ = ("step", "proprio", "chunks", "vlm")

    def __init__(self, step, proprio, chunks, sightings, names, index, vlm=None):
        self.step = step
        self.proprio = Window.of(proprio)
        self.chunks = chunks
        self.vlm = vlm
        self._columns(sightings)
        self._names = names
        self._index = index

    def latest(self):
        """The window's latest proprioception, or None."""
        return self.proprio[-1] if self.proprio else None

    def vlm_done(self):
        return self.vlm is not None and self.vlm.done

    def vlm_age(self):
        """Control steps since the VLM's question was asked, when there is an answer."""
        if self.vlm is None:
            return None
        return max(0, self.step - getattr(self.vlm, "asked_at", self.step))


def nearest(keypoints, to, accept=lambda k: True):
    """The keypoint nearest `to` in the table plane among those `accept` takes, or None."""
    best = None
    best_d = 0.0
    for k in keypoints:
        if accept(k):
            d = k.position.distance_xy(to)
            if best is None or d < best_d:
                best, best_d = k, d
    return best
