"""The stage vocabulary of tabletop memory tasks, and the evidence rules that judge each stage.

RoboMemArena (and hymes' arena) name their ordered primitive stages in a small grammar: "pick
butter", "place butter in plate 2", "pour 1", "press 2", "open microwave", "return to rest".
`Skill.parse` reads a name into one of the classes below (match on them: `case Pick(obj):`),
`skill.name()` writes it back, and `skill_stage` starts a stage with the sub-instruction and the
VLM question filled in. The rules take every threshold as an argument, so each program owns its
numbers.
"""

from dataclasses import dataclass
import math
import re

from .constraint import reach
from .plan import stage
from .verify import ee_above, ee_near, gripper_above, gripper_below

_sqrt = math.sqrt

#: Gripper opening at or below which the jaw counts as shut (the SO-101's jaw is about 10 cm wide
#: open: 0.3 is closed onto anything the tabletop tasks handle).
GRIPPER_SHUT = 0.3
#: Gripper opening at or above which a held object counts as let go (more than half open).
GRIPPER_RELEASED = 0.55
REST_STAGE = "return to rest"
#: Within this distance of a steering point in the table plane, an end effector below the
#: approach height is coming down beside it (`approach_guarded`), metres.
BESIDE_M = 0.10

_NUMBER = re.compile(r"\+?[0-9]+")
#: Stage names read so far, and the most kept.
_parsed = {}
_PARSED_MAX = 1024


def _times(n):
    return "once" if n == 1 else f"{n} times"


class Skill:
    """What a stage does, read from (and written as) its name."""

    __slots__ = ()

    @staticmethod
    def parse(name):
        """Read a stage name; names outside the grammar are `Other`. Skills are immutable, so a
        name read once is answered from a table after (a program reads its plan's names at
        every call)."""
        skill = _parsed.get(name)
        if skill is None:
            if len(_parsed) >= _PARSED_MAX:
                _parsed.clear()
            skill = _parsed[name] = Skill._parse(name)
        return skill

    @staticmethod
    def _parse(name):
        name = name.strip()
        if name.startswith("pick "):
            rest = name[5:]
            if rest.endswith(" again"):
                return PickAgain(rest[:-6].strip())
            return Pick(rest.strip())
        if name.startswith("place "):
            rest = name[6:]
            if rest.endswith(" was"):
                obj, sep, other = rest[:-4].partition(" where ")
                if sep:
                    return PlaceWhere(obj.strip(), other.strip())
            obj, sep, container = rest.partition(" in ")
            if sep:
                return PlaceIn(obj.strip(), container.strip())
        if name.startswith("put "):
            obj, sep, place = name[4:].partition(" back on ")
            if sep:
                return PutBack(obj.strip(), place.strip())
        if name.startswith("lift "):
            return Lift(name[5:].strip())
        for prefix, kind in (("pour ", Pour), ("press ", Press)):
            if name.startswith(prefix):
                digits = name[len(prefix) :].strip()
                if _NUMBER.fullmatch(digits) and int(digits) < (1 << 32):
                    return kind(int(digits))
        if name.startswith("open "):
            return Open(name[5:].strip())
        if name == REST_STAGE:
            return Rest()
        if name.startswith("close "):
            return Close(name[6:].strip())
        return Other(name)

    def instruction(self):
        """The policy's sub-instruction while this skill's stage is active: the stage name for
        the motor skills the demonstrations are labelled with, "" for `Rest` and `Other`."""
        return self.name()

    def question(self):
        """The question put to the VLM about this skill's completion (None for `Other`)."""
        return None


@dataclass(frozen=True, slots=True)
class Pick(Skill):
    object: str

    def name(self):
        return f"pick {self.object}"

    def question(self):
        return f"Is the robot holding the {self.object}?"


@dataclass(frozen=True, slots=True)
class PickAgain(Skill):
    object: str

    def name(self):
        return f"pick {self.object} again"

    def question(self):
        return f"Is the robot holding the {self.object}?"


@dataclass(frozen=True, slots=True)
class PlaceIn(Skill):
    object: str
    container: str

    def name(self):
        return f"place {self.object} in {self.container}"

    def question(self):
        return f"Is the {self.object} in the {self.container}?"


@dataclass(frozen=True, slots=True)
class PlaceWhere(Skill):
    object: str
    other: str

    def name(self):
        return f"place {self.object} where {self.other} was"

    def question(self):
        return f"Is the {self.object} on the table where the {self.other} was?"


@dataclass(frozen=True, slots=True)
class PutBack(Skill):
    object: str
    place: str

    def name(self):
        return f"put {self.object} back on {self.place}"

    def question(self):
        return f"Is the {self.object} back on the {self.place}?"


@dataclass(frozen=True, slots=True)
class Lift(Skill):
    object: str

    def name(self):
        return f"lift {self.object}"

    def question(self):
        return f"Is the robot holding the {self.object} up in the air?"


@dataclass(frozen=True, slots=True)
class Pour(Skill):
    n: int

    def name(self):
        return f"pour {self.n}"

    def question(self):
        return f"Has the robot poured at least {_times(self.n)} so far?"


@dataclass(frozen=True, slots=True)
class Press(Skill):
    n: int

    def name(self):
        return f"press {self.n}"

    def question(self):
        return f"Has the button been pressed at least {_times(self.n)} so far?"


@dataclass(frozen=True, slots=True)
class Open(Skill):
    thing: str

    def name(self):
        return f"open {self.thing}"

    def question(self):
        return f"Is the {self.thing} open?"


@dataclass(frozen=True, slots=True)
class Close(Skill):
    thing: str

    def name(self):
        return f"close {self.thing}"

    def question(self):
        return f"Is the {self.thing} closed?"


@dataclass(frozen=True, slots=True)
class Rest(Skill):
    def name(self):
        return REST_STAGE

    def instruction(self):
        return ""

    def question(self):
        return "Is the arm back at rest?"


@dataclass(frozen=True, slots=True)
class Other(Skill):
    text: str

    def name(self):
        return self.text

    def instruction(self):
        return ""


def skill_stage(skill):
    """A stage for `skill`: its name, sub-instruction and VLM question."""
    builder = stage(skill.name(), skill.instruction())
    q = skill.question()
    return builder.ask(q) if q is not None else builder


def reach_above(point, height_m):
    """Steer toward a point `height_m` above `point`, over every chunk step."""
    return reach(point.raised(height_m))


def approach(ee, point, above_m, at_m, over_m):
    return approach_weighted(ee, point, above_m, at_m, over_m, 1.0)


def approach_weighted(ee, point, above_m, at_m, over_m, at_weight):
    """To `above_m` over `point` while `ee` is further than `over_m` from it in the table plane,
    then to `at_m` over it, weighted `at_weight`."""
    if ee.distance_xy(point) > over_m:
        return reach_above(point, above_m)
    return reach_above(point, at_m).weighted(at_weight)


def approach_guarded(ee, point, above_m, at_m, over_m, at_weight, low_weight):
    """`approach_weighted`, weighted `low_weight` too while the end effector comes down beside
    the point (within `BESIDE_M`, not over it, below the approach height)."""
    term = approach_weighted(ee, point, above_m, at_m, over_m, at_weight)
    off = ee.distance_xy(point)
    if over_m < off <= BESIDE_M and ee.z < point.z + above_m:
        return term.weighted(low_weight)
    return term


def steer_until_over(ee, point, above_m, over_m):
    """Steer `above_m` over `point` until `ee` is within `over_m` of it in the table plane, then
    not at all (None)."""
    if ee.distance_xy(point) > over_m:
        return reach_above(point, above_m)
    return None


#: The binding `Memory.track_grasp` keeps: where the tool point was when the jaw last shut.
JAW_SHUT_AT = "jaw shut at"
#: The latch `Memory.track_grasp` keeps: the jaw is shut (set at `GRIPPER_SHUT`, cleared at
#: `GRIPPER_RELEASED`).
_JAW_SHUT = "jaw shut"


def holding_rule(obj, jaw_shut_at, lifted_m, radius_m):
    """The declarable part of `holding`, for a stage's rule, by source (EVALUATION.md rule 1):
    proprio, the jaw shut (at or below `GRIPPER_SHUT`) and the end effector at least `lifted_m`
    above where it was when the jaw shut (`jaw_shut_at`, `Memory.jaw_shut_at()`; with no grasp on,
    None, the proprio part cannot hold); perception, the end effector within `radius_m` of `obj`'s
    keypoint. Declare it only once perception has reported `obj`."""
    if jaw_shut_at is not None:
        lifted = ee_above(jaw_shut_at.z + lifted_m)
    else:
        lifted = gripper_above(GRIPPER_RELEASED)
    return [gripper_below(GRIPPER_SHUT), lifted, ee_near(obj, radius_m)]


def released_at_rule(keypoint, above_m, half_extent_m):
    """The declarable part of `released_in` and `resting_near`, for a stage's rule, by source:
    proprio, the gripper let go (at or above `GRIPPER_RELEASED`); perception, with `keypoint` (the
    place's keypoint name), the end effector within `above_m + half_extent_m` of its live
    position. A place that is no keypoint (None) has no perception part: a fixed point taken from
    perception would pass for the robot's own sensing."""
    rule = [gripper_above(GRIPPER_RELEASED)]
    if keypoint is not None:
        rule.append(ee_near(keypoint, above_m + half_extent_m))
    return rule


def holding(evidence, obj, rest, lifted_m, radius_m):
    """The latest sample shows the jaw shut on `obj`, lifted at least `lifted_m` above `rest`."""
    p = evidence.latest()
    k = evidence.keypoint(obj)
    if p is None or k is None:
        return False
    return (
        p.gripper <= GRIPPER_SHUT
        and k.visible
        and k.position.distance(p.ee_position) <= radius_m
        and k.position.z >= rest.z + lifted_m
    )


def released_in(evidence, obj, container, half_extent_m):
    """Let go with `obj`'s keypoint over `container`'s footprint."""
    p = evidence.latest()
    k = evidence.keypoint(obj)
    if p is None or k is None:
        return False
    return (
        p.gripper >= GRIPPER_RELEASED
        and abs(k.position.x - container.x) <= half_extent_m
        and abs(k.position.y - container.y) <= half_extent_m
    )


def resting_near(evidence, obj, spot, radius_m, max_rise_m):
    """Let go with `obj` visible, within `radius_m` of `spot` and no more than `max_rise_m` above."""
    p = evidence.latest()
    k = evidence.keypoint(obj)
    if p is None or k is None:
        return False
    return (
        p.gripper >= GRIPPER_RELEASED
        and k.visible
        and k.position.distance_xy(spot) <= radius_m
        and k.position.z <= spot.z + max_rise_m
    )


def pressed(evidence, top, depth_m, radius_m):
    """Some sample of the window has the end effector more than `depth_m` below `top` within
    `radius_m` of it in the table plane."""
    floor = top.z - depth_m
    e = evidence.proprio.ee_positions
    tx, ty = top.x, top.y
    for j in range(0, len(e), 3):
        dx = e[j] - tx
        dy = e[j + 1] - ty
        if _sqrt(dx * dx + dy * dy) <= radius_m and e[j + 2] < floor:
            return True
    return False


def tipped(evidence, roll_at_grasp, min_tilt_rad, over, radius_m):
    """Every sample of the (non-empty) window has the wrist rolled past `min_tilt_rad` over
    `over`."""
    w = evidence.proprio
    if not w:
        return False
    e = w.ee_positions
    ox, oy, oz = over.x, over.y, over.z
    for j in range(len(w)):
        if not abs(w.wrist_roll(j) - roll_at_grasp) > min_tilt_rad:
            return False
        dx = e[3 * j] - ox
        dy = e[3 * j + 1] - oy
        if not _sqrt(dx * dx + dy * dy) <= radius_m:
            return False
        if not e[3 * j + 2] > oz:
            return False
    return True


def let_go_elsewhere(observation, obj, place, radius_m, held_radius_m):
    """`obj` let go somewhere other than `place`."""
    p = observation.proprio
    k = observation.keypoint(obj)
    return (
        k is not None
        and p.gripper >= GRIPPER_RELEASED
        and k.position.distance(p.ee_position) > held_radius_m
        and k.position.distance_xy(place) > radius_m
    )


def travel(position, closed, axis):
    """How far a handle at `position` has travelled from `closed` along unit `axis`, metres."""
    return (
        (position.x - closed.x) * axis.x
        + (position.y - closed.y) * axis.y
        + (position.z - closed.z) * axis.z
    )
