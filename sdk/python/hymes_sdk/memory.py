"""The memory s_t = (plan, rho_t, B_t, N_t, F_t), with accessors by name.

Missing names read as "nothing yet": counter 0, latch False, binding None. Writers insert or
overwrite, keeping each part in insertion order so traces read naturally. The memory remembers
which parts a call wrote: `update` sends the host only those (`memory-patch`), as the Rust SDK
does.

Bindings hold text (`str`), numbers (`float`) or points (`Vec3`); treat a point read from memory
as a value (`p.raised(0.04)` makes a new one): changing it in place changes the memory without
telling the host.

Patterns on top of the accessors, as in the Rust SDK:
- last-seen positions: `remember_position`, `refresh_seen`, `locate`, `seen`;
- re-arming latches: `armed`, `disarm`, `rearm_when`;
- honest perception: `track_fixture` (a fixture's position is the mean of its sightings, bound
  as `at <name>`), `track_resting` (an object lying still, `seen <name>`), `fixture`;
- the robot's own jaw: `track_grasp` (where the tool point was when the jaw shut, bound as
  `jaw shut at`), `jaw_shut_at`, for `holding_rule`.
"""

from ._wire import Vec3, wire
from .plan import as_stage
from .skills import _JAW_SHUT, GRIPPER_RELEASED, GRIPPER_SHUT, JAW_SHUT_AT, Pick, PickAgain, Skill

SEEN_PREFIX = "seen "
FIXTURE_PREFIX = "at "
#: Sightings a fixture's mean is taken over (about 1 mm of perception's 5 mm noise).
FIXTURE_SAMPLES = 32


def _value(v):
    """A binding's value from the interface's `value`."""
    return v.value


def _wire_value(v):
    if isinstance(v, str):
        return wire.Value_Text(v)
    if isinstance(v, Vec3):
        return wire.Value_Point(v)
    return wire.Value_Number(float(v))


def _mean_into(mean, n, sample):
    w = 1.0 / (n + 1.0)
    return Vec3(
        mean.x + (sample.x - mean.x) * w,
        mean.y + (sample.y - mean.y) * w,
        mean.z + (sample.z - mean.z) * w,
    )


class Memory:
    """The memory a program reads and, in `update`, writes."""

    __slots__ = (
        "_plan",
        "active",
        "_bindings",
        "_counters",
        "_latches",
        "_written",
        "_skills",
        "_kinds",
    )

    def __init__(self, plan=()):
        self._plan = [as_stage(s) for s in plan]
        self._skills = None
        self._kinds = None
        self.active = 0
        self._bindings = {}
        self._counters = {}
        self._latches = {}
        self._written = 0

    # Which parts were written (bits of `_written`).
    _PLAN, _BINDINGS, _COUNTERS, _LATCHES = 1, 2, 4, 8

    @classmethod
    def from_wire(cls, m):
        memory = cls.__new__(cls)
        memory._plan = list(m.plan)
        memory._skills = None
        memory._kinds = None
        memory.active = m.active
        memory._bindings = {b.name: b.value.value for b in m.bindings}
        memory._counters = {c.name: c.value for c in m.counters}
        memory._latches = {latch.name: latch.value for latch in m.latches}
        memory._written = 0
        return memory

    def to_wire(self):
        return wire.Memory(
            list(self._plan),
            self.active,
            self._wire_bindings(),
            self._wire_counters(),
            self._wire_latches(),
        )

    def _wire_bindings(self):
        return [wire.Binding(n, _wire_value(v)) for n, v in self._bindings.items()]

    def _wire_counters(self):
        return [wire.Counter(n, v) for n, v in self._counters.items()]

    def _wire_latches(self):
        return [wire.Latch(n, v) for n, v in self._latches.items()]

    def patch(self):
        """What this call wrote, for the host."""
        w = self._written
        return wire.MemoryPatch(
            self.active,
            list(self._plan) if w & Memory._PLAN else None,
            self._wire_bindings() if w & Memory._BINDINGS else None,
            self._wire_counters() if w & Memory._COUNTERS else None,
            self._wire_latches() if w & Memory._LATCHES else None,
        )

    def __eq__(self, other):
        return isinstance(other, Memory) and (
            self._plan,
            self.active,
            self._bindings,
            self._counters,
            self._latches,
        ) == (other._plan, other.active, other._bindings, other._counters, other._latches)

    def __repr__(self):
        return (
            f"Memory(active={self.active}, plan={[s.name for s in self._plan]}, "
            f"bindings={self._bindings}, counters={self._counters}, latches={self._latches})"
        )

    # The plan and its cursor.

    @property
    def plan(self):
        """The ordered stages. To change them, use `plan_mut()`."""
        return self._plan

    def plan_mut(self):
        """The plan, to change it (the host gets it back whole)."""
        self._written |= Memory._PLAN
        self._skills = None
        self._kinds = None
        return self._plan

    def set_plan(self, stages):
        """Replace the plan."""
        self._plan = [as_stage(s) for s in stages]
        self._skills = None
        self._kinds = None
        self._written |= Memory._PLAN

    def set_active(self, index):
        """Make stage `index` active (no further than "done", the plan's length)."""
        self.active = min(int(index), len(self._plan))

    def stage(self):
        """The active stage, or None once the plan is complete."""
        a = self.active
        return self._plan[a] if a < len(self._plan) else None

    def stage_name(self):
        a = self.active
        return self._plan[a].name if a < len(self._plan) else None

    def is_done(self):
        return self.active >= len(self._plan)

    def advance(self):
        """Move to the next stage (no further than "done")."""
        if self.active < len(self._plan):
            self.active += 1

    def retreat(self):
        """Go back to the previous stage (no further than the first)."""
        self.active = min(max(self.active - 1, 0), len(self._plan))

    # N_t.

    @property
    def counters(self):
        """N_t as a dict, in insertion order (read only: write with `set_counter`)."""
        return self._counters

    def counter(self, name):
        return self._counters.get(name, 0)

    def set_counter(self, name, value):
        value = int(value)
        c = self._counters
        if c.get(name) != value or name not in c:
            c[name] = value
            self._written |= Memory._COUNTERS

    def increment(self, name):
        """Add one to counter `name` and return the new value."""
        value = self._counters.get(name, 0) + 1
        self.set_counter(name, value)
        return value

    # F_t.

    @property
    def latches(self):
        """F_t as a dict, in insertion order (read only: write with `set_latch`)."""
        return self._latches

    def latch(self, name):
        return self._latches.get(name, False)

    def set_latch(self, name, value):
        value = bool(value)
        latches = self._latches
        if name not in latches or latches[name] != value:
            latches[name] = value
            self._written |= Memory._LATCHES

    def armed(self, name):
        """Whether the re-arming latch `name` is armed; an unset latch is armed."""
        return self._latches.get(name, True)

    def disarm(self, name):
        self.set_latch(name, False)

    def rearm(self, name):
        self.set_latch(name, True)

    def rearm_when(self, name, condition):
        """Re-arm latch `name` when `condition` holds."""
        if condition:
            self.set_latch(name, True)

    # B_t.

    @property
    def bindings(self):
        """B_t as a dict, in insertion order (read only: write with `bind`)."""
        return self._bindings

    def binding(self, name):
        return self._bindings.get(name)

    def text(self, name):
        v = self._bindings.get(name)
        return v if isinstance(v, str) else None

    def number(self, name):
        v = self._bindings.get(name)
        return v if isinstance(v, float) else None

    def point(self, name):
        v = self._bindings.get(name)
        return v if isinstance(v, Vec3) else None

    def bind(self, name, value):
        """Bind `name` to text, a number or a point."""
        if isinstance(value, bool) or not isinstance(value, (str, Vec3, int, float)):
            raise TypeError(
                f"binding {name!r}: a value is text, a number or a Vec3, not {type(value).__name__}"
            )
        if isinstance(value, int):
            value = float(value)
        b = self._bindings
        if name in b:
            old = b[name]
            if type(old) is type(value) and old == value:
                return
        b[name] = value
        self._written |= Memory._BINDINGS

    bind_text = bind
    bind_point = bind

    def bind_number(self, name, number):
        self.bind(name, float(number))

    # Last-seen positions.

    def remember_position(self, observation, name):
        """Bind `seen <name>` to where `observation` puts keypoint `name`; return it (None,
        binding nothing, when there is no such keypoint)."""
        point = observation.position(name)
        if point is None:
            return None
        self.bind(SEEN_PREFIX + name, point)
        return point

    def remember_landing(self, observation, name):
        """Re-bind `seen <name>` where `observation` puts it now, no higher than remembered."""
        now = observation.position(name)
        if now is None:
            return None
        before = self.seen(name)
        z = now.z if before is None else min(before.z, now.z)
        point = Vec3(now.x, now.y, z)
        self.bind(SEEN_PREFIX + name, point)
        return point

    def refresh_seen(self, observation, names):
        for name in names:
            if observation.sees(name):
                self.remember_position(observation, name)

    def seen(self, name):
        return self.point(SEEN_PREFIX + name)

    def resting_or_located(self, observation, name):
        seen = self.seen(name)
        return seen if seen is not None else self.locate(observation, name)

    def locate(self, observation, name):
        """Where `name` is as far as this memory knows: its position now when seen, else the
        remembered `seen <name>`, else perception's last known position."""
        k = observation.keypoint(name)
        if k is not None and k.visible:
            return k.position
        seen = self.seen(name)
        if seen is not None:
            return seen
        return None if k is None else k.position

    # Honest perception: averaged positions.

    def track_fixture(self, observation, name, samples=FIXTURE_SAMPLES):
        """Fold this sighting of fixture `name` into its mean (`at <name>`, up to `samples`
        sightings); return the mean, or None while it was never seen."""
        binding = FIXTURE_PREFIX + name
        counter = "sightings " + name
        n = self.counter(counter)
        current = self.point(binding)
        if n < samples:
            k = observation.keypoint(name)
            if k is not None and k.visible:
                if current is not None and n > 0:
                    mean = _mean_into(current, n, k.position)
                else:
                    mean = k.position
                self.bind(binding, mean)
                self.set_counter(counter, n + 1)
                return mean
        return current

    track_fixture_up_to = track_fixture

    def fixture(self, observation, name):
        """Fixture `name`'s averaged position, else where perception puts it."""
        p = self.point(FIXTURE_PREFIX + name)
        return p if p is not None else observation.position(name)

    def track_resting(self, observation, name, held_radius_m, moved_m):
        """Fold a sighting of `name` lying still (visible, not in the gripper) into `seen <name>`;
        a sighting further than `moved_m` from the mean starts it again."""
        binding = SEEN_PREFIX + name
        counter = "rest sightings " + name
        current = self.point(binding)
        k = observation.keypoint(name)
        if k is None or not k.visible:
            return current
        p = observation.proprio
        free = p.gripper >= GRIPPER_RELEASED or k.position.distance(p.ee_position) > held_radius_m
        if not free:
            return current
        n = self.counter(counter)
        if current is not None and n > 0 and current.distance(k.position) <= moved_m:
            if n >= FIXTURE_SAMPLES:
                return current
            mean, n = _mean_into(current, n, k.position), n + 1
        else:
            mean, n = k.position, 1
        self.bind(binding, mean)
        self.set_counter(counter, n)
        return mean

    # The robot's own jaw (proprioception only).

    def track_grasp(self, observation):
        """Follow the robot's own jaw: when it shuts (at or below `GRIPPER_SHUT`) remember where
        the tool point was (`JAW_SHUT_AT`); when it opens again (at or above `GRIPPER_RELEASED`)
        forget that a grasp is on. Call it on every observation of a program that declares
        `holding_rule`s."""
        p = observation.proprio
        shut = self._latches.get(_JAW_SHUT, False)
        if p.gripper <= GRIPPER_SHUT and not shut:
            self.set_latch(_JAW_SHUT, True)
            self.bind(JAW_SHUT_AT, p.ee_position)
        elif p.gripper >= GRIPPER_RELEASED and shut:
            self.set_latch(_JAW_SHUT, False)

    def jaw_shut_at(self):
        """Where the tool point was when the jaw shut, while it stays shut (`track_grasp`), else
        None."""
        return self.point(JAW_SHUT_AT) if self._latches.get(_JAW_SHUT, False) else None

    # Skills (see skills.py).

    def skill(self):
        """The active stage's `Skill`, or None once the plan is complete."""
        name = self.stage_name()
        return None if name is None else Skill.parse(name)

    def repick(self, obj):
        """Go back to the previous stage when it picks `obj`; return whether it did."""
        if self.active == 0 or self.active - 1 >= len(self._plan):
            return False
        previous = Skill.parse(self._plan[self.active - 1].name)
        if isinstance(previous, (Pick, PickAgain)) and previous.object == obj:
            self.retreat()
            return True
        return False

    def declare(self, stage_name, rule):
        """Declare `rule` as the verification rule of every stage named `stage_name`; the plan
        is written back only when a rule changes."""
        rule = list(rule)
        if any(s.name == stage_name and s.verify.rule != rule for s in self._plan):
            for s in self.plan_mut():
                if s.name == stage_name:
                    s.verify.rule = list(rule)

    def declare_rules(self, rule_for, kinds=None):
        """`declare` the rule `rule_for(memory, skill)` gives each stage (None: keep its rule).
        `kinds`, a class or a tuple of `Skill` classes, names the skills `rule_for` answers for:
        the other stages keep their rules without a call (a Python call costs some 3,000
        instructions in the sandbox, and a program declares at every `update`)."""
        # The plan's skills (and those of `kinds`) are kept until the plan is written
        # (`plan_mut`, `set_plan`).
        skills = self._skills
        if skills is None:
            self._skills = skills = [Skill.parse(s.name) for s in self._plan]
        if kinds is not None:
            kept = self._kinds
            if kept is None or kept[0] != kinds:
                kept = self._kinds = (kinds, [k for k in skills if isinstance(k, kinds)])
            skills = kept[1]
        for skill in skills:
            rule = rule_for(self, skill)
            if rule is not None:
                self.declare(skill.name(), rule)
