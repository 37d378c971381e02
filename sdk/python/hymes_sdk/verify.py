"""Verification helpers: proprioceptive checks, the per-query judgment d_r and the k-of-w vote."""

import enum

from ._wire import Judgment, wire
from .constraint import target

_inf = float("inf")


def gripper_below(max_opening):
    """Gripper opening at or below `max_opening` (0 closed .. 1 open)."""
    return wire.ProprioCheck_GripperBelow(float(max_opening))


def gripper_above(min_opening):
    """Gripper opening at or above `min_opening`."""
    return wire.ProprioCheck_GripperAbove(float(min_opening))


def ee_near(to, radius_m):
    """End effector within `radius_m` of a keypoint (by name) or a point."""
    return wire.ProprioCheck_EeNear(wire.Via(target(to), float(radius_m)))


def ee_below(height_m):
    """End effector at or below `height_m`."""
    return wire.ProprioCheck_EeBelow(float(height_m))


def ee_above(height_m):
    """End effector at or above `height_m`."""
    return wire.ProprioCheck_EeAbove(float(height_m))


def check(c, proprio, keypoints):
    """Whether check `c` holds on `proprio`, keypoints read from `keypoints` (an observation or
    evidence: anything with `.keypoint(name)`)."""
    ee = proprio.ee_position
    if isinstance(c, wire.ProprioCheck_GripperBelow):
        return proprio.gripper <= c.value
    if isinstance(c, wire.ProprioCheck_GripperAbove):
        return proprio.gripper >= c.value
    if isinstance(c, wire.ProprioCheck_EeBelow):
        return ee.z <= c.value
    if isinstance(c, wire.ProprioCheck_EeAbove):
        return ee.z >= c.value
    if isinstance(c, wire.ProprioCheck_EeNear):
        t = c.value.target
        if isinstance(t, wire.Target_Point):
            point = t.value
        else:
            k = keypoints.keypoint(t.value)
            if k is None:
                return False
            point = k.position
        return ee.distance(point) <= c.value.radius_m
    raise TypeError(f"not a proprio check: {c!r}")


class CheckSource(enum.Enum):
    """The PACE source a check is evidence of (EVALUATION.md rule 1): the robot's own sensing
    (the gripper, the end effector against fixed heights and points) or perception (the end
    effector against a keypoint). The host splits a stage's declared rule the same way for PACE's
    ablation arms (`--pace proprio-only` judges the proprio part alone), so a fixed point a
    program took from perception must not be declared: it would pass for proprioception."""

    PROPRIO = "proprio"
    PERCEPTION = "perception"


def source(c):
    """Which source check `c` is evidence of."""
    if isinstance(c, wire.ProprioCheck_EeNear) and isinstance(
        c.value.target, wire.Target_Keypoint
    ):
        return CheckSource.PERCEPTION
    return CheckSource.PROPRIO


def rule_parts(rule, proprio, keypoints):
    """A rule's proprio and perception parts on one sample: each the AND of that source's checks,
    None when the rule has none of that kind (the host's split, for a program's own tests)."""

    def part(want):
        held = None
        for c in rule:
            if source(c) is want:
                held = check(c, proprio, keypoints) and (held is None or held)
        return held

    return part(CheckSource.PROPRIO), part(CheckSource.PERCEPTION)


def judge(verification, evidence):
    """d_r for a stage's declared verification: its checks on the latest proprioception OR the
    VLM's verdict (paper eq. 10)."""
    latest = evidence.latest()
    proprio = (
        latest is not None
        and bool(verification.rule)
        and all(check(c, latest, evidence) for c in verification.rule)
    )
    vlm = evidence.vlm is not None and evidence.vlm.done
    if proprio and vlm:
        reason = "proprioception and VLM agree"
    elif proprio:
        reason = "proprioceptive rule holds"
    elif vlm:
        reason = "VLM judged done"
    else:
        reason = "no evidence of completion"
    return Judgment(proprio or vlm, proprio, reason)


def judge_rule(rule, evidence, what):
    """d_r = e_prop OR e_vlm for a rule the program evaluated itself; `what` names the rule."""
    return _judged(bool(rule), evidence.vlm is not None and evidence.vlm.done, what)


def _judged(rule, vlm, what):
    if rule and vlm:
        reason = f"{what}; the VLM agrees"
    elif rule:
        reason = what
    elif vlm:
        reason = "VLM judged done"
    else:
        reason = f"not yet: {what}"
    return Judgment(rule or vlm, rule, reason)


def judge_confident(rule, evidence, what, min_confidence):
    """`judge_rule`, trusting the VLM's "done" only at `min_confidence` or more (a VLM asked about
    what it cannot see answers with a low-confidence guess)."""
    v = evidence.vlm
    vlm = v is not None and v.done and v.confidence >= min_confidence
    return _judged(bool(rule), vlm, what)


def judge_unless_seen(rule, evidence, what, min_confidence, obj):
    """`judge_confident`, with the VLM not asked about `obj` while perception sees it (the rule on
    its keypoint already judges what the camera shows)."""
    k = evidence.keypoint(obj)
    seen = k is not None and k.visible
    return judge_confident(rule, evidence, what, _inf if seen else min_confidence)


def vote(k, w, judgments):
    """The k-of-w vote (paper eq. 11): at least `k` of the last `w` judgments are true."""
    window = list(judgments)[-w:] if w > 0 else []
    return sum(1 for d in window if d) >= k
