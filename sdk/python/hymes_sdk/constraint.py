"""Constraint constructors: `reach("butter").on_last()`, `keep_above(0.05).weighted(0.5)`, and
sums (`reach(p) + avoid(q, 0.03)` is a `Constraint` of both terms).

A target is a keypoint's name (a `str`, grounded by the host) or a point (`Vec3`).
"""

from ._wire import Constraint, Term, Vec3, wire

ALL = wire.Steps_All()
LAST = wire.Steps_Last()


def target(t):
    """A keypoint name or a point as the interface's `target`."""
    if isinstance(t, str):
        return wire.Target_Keypoint(t)
    if isinstance(t, Vec3):
        return wire.Target_Point(t)
    if isinstance(t, (wire.Target_Keypoint, wire.Target_Point)):
        return t
    raise TypeError(f"a target is a keypoint name or a Vec3, not {type(t).__name__}")


def _term(kind):
    return Term(kind, 1.0, ALL)


def reach(to):
    """R = -||ee - target||^2 over the selected steps (paper eq. 7)."""
    return _term(wire.TermKind_Reach(target(to)))


def via(to, radius_m):
    """Pass within `radius_m` of the target at some step (a soft minimum)."""
    return _term(wire.TermKind_ViaPoint(wire.Via(target(to), float(radius_m))))


def keep_above(height_m):
    """Keep the end effector above a height, metres."""
    return _term(wire.TermKind_KeepAbove(float(height_m)))


def avoid(center, radius_m):
    """Stay out of a sphere."""
    return _term(wire.TermKind_Avoid(wire.Sphere(target(center), float(radius_m))))


def gripper(state):
    """Desired gripper state: `GripperState.OPEN` or `GripperState.CLOSED` (or "open"/"closed")."""
    if isinstance(state, str):
        state = {"open": wire.GripperState.OPEN, "closed": wire.GripperState.CLOSED}[state]
    return _term(wire.TermKind_Gripper(state))


def _weighted(self, weight):
    """This term with weight `weight`."""
    return Term(self.kind, float(weight), self.steps)


def _on_last(self):
    """This term on the chunk's last step only (the paper's ee(a))."""
    return Term(self.kind, self.weight, LAST)


def _on_first(self, n):
    """This term on the chunk's first `n` steps."""
    return Term(self.kind, self.weight, wire.Steps_First(int(n)))


def _on_steps(self, start, end):
    """This term on steps start..end (end exclusive)."""
    return Term(self.kind, self.weight, wire.Steps_Range(wire.StepRange(int(start), int(end))))


def _term_add(self, other):
    if isinstance(other, Term):
        return Constraint([self, other], None)
    return NotImplemented


Term.weighted = _weighted
Term.on_last = _on_last
Term.on_first = _on_first
Term.on_steps = _on_steps
Term.__add__ = _term_add


def none():
    """No terms, no custom reward: do not steer."""
    return Constraint([], None)


def of(*terms):
    """The sum of `terms`."""
    return Constraint(list(terms), None)


def constraint(c):
    """A `Constraint` from a constraint, a term, `None` (do not steer) or a list of terms."""
    if isinstance(c, Constraint):
        return c
    if c is None:
        return Constraint([], None)
    if isinstance(c, Term):
        return Constraint([c], None)
    if isinstance(c, (list, tuple)):
        return Constraint(list(c), None)
    raise TypeError(f"expected a Constraint, a Term or None, not {type(c).__name__}")


def _constraint_add(self, other):
    if isinstance(other, Term):
        return Constraint(self.terms + [other], self.custom)
    if isinstance(other, Constraint):
        return Constraint(self.terms + other.terms, self.custom or other.custom)
    return NotImplemented


def _with_reward(self, key, params, weight):
    """This constraint plus the program's own reward `key` (the `reward` export)."""
    return Constraint(self.terms, wire.ProgramReward(key, [float(p) for p in params], float(weight)))


def _is_none(self):
    return not self.terms and self.custom is None


Constraint.__add__ = _constraint_add
Constraint.with_reward = _with_reward
Constraint.is_none = _is_none
