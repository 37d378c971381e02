"""What a program sees, put back together: the interface sends keypoint names once
(`sync.names`) and each call only the sightings, so `Observation` and `Evidence` pair them on
demand. Looking a keypoint up by name costs a dict lookup; nothing is converted that the program
does not read (building 16 keypoint objects per call was most of a trivial call's cost).
"""

from ._wire import GRIPPER_SHUT_DEFAULT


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


class _Named:
    """Keypoints by name over the interface's sightings and the scene's names."""

    __slots__ = ()

    def keypoint(self, name):
        """The keypoint `name`, or None when perception has not reported it."""
        i = self._index.get(name)
        if i is None:
            return None
        s = self._sightings[i]
        return Keypoint(self._names[i], s.position, s.visible, s.confidence)

    def position(self, name):
        """Where perception puts `name` (its last known position when hidden), or None."""
        i = self._index.get(name)
        return None if i is None else self._sightings[i].position

    def sees(self, name):
        """Whether perception sees `name` now."""
        i = self._index.get(name)
        return i is not None and self._sightings[i].visible

    def names(self):
        """The scene's keypoint names, in perception's order."""
        return self._names

    @property
    def keypoints(self):
        """Every keypoint, in perception's order."""
        return [
            Keypoint(n, s.position, s.visible, s.confidence)
            for n, s in zip(self._names, self._sightings)
        ]


class Observation(_Named):
    """What the program sees at a control step (o_t): `step`, `time_s`, `proprio`, `cue`, and the
    keypoints by name (`keypoint`, `position`, `sees`, `keypoints`)."""

    __slots__ = ("step", "time_s", "proprio", "cue", "_sightings", "_names", "_index")

    def __init__(self, step, time_s, proprio, sightings, names, index, cue=None):
        self.step = step
        self.time_s = time_s
        self.proprio = proprio
        self.cue = cue
        self._sightings = sightings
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
        s = self._sightings[i]
        return s.visible and s.position.distance(p.ee_position) <= radius_m


class Evidence(_Named):
    """What `verify` judges from (the verification window W_t): `step`, `proprio` (oldest
    first), `chunks`, `vlm` and the latest keypoints by name."""

    __slots__ = ("step", "proprio", "chunks", "vlm", "_sightings", "_names", "_index")

    def __init__(self, step, proprio, chunks, sightings, names, index, vlm=None):
        self.step = step
        self.proprio = proprio
        self.chunks = chunks
        self.vlm = vlm
        self._sightings = sightings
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
