# hymes: interface 0.4.0
"""Counting: pour, or press a button, N times (the Python port of plugins/counting).

The memory program for the arena's counting tasks and the button task:

- "pour the tomato sauce over the cookies twice, then put the tomato sauce in the bowl drainer"
- "put the butter in the frypan, pour the tomato sauce over it twice, then put the tomato sauce
  in the bowl drainer"
- "press the button as many times as the card shows" (the count is on a cue card that is gone
  after the first steps: `init` reads it and binds it)

It is plugins/counting/src/lib.rs line for line, on the Python SDK: the same plan, the same
memory (bindings, counters and latches of the same names, in the same order), the same
thresholds and the same arithmetic, so it gives the same episodes and the same bench row on the
same seeds (host/cli/tests/python.rs checks it). The reasons for every threshold are written
there; here each carries its one-line summary.

Build: `hymes build plugins-py/counting -o target/counting-py.wasm`.
"""

from hymes_sdk import (
    Err,
    Memory,
    Pick,
    PlaceIn,
    Pour,
    Press,
    Program,
    Rest,
    FIXTURE_PREFIX,
    approach_guarded,
    avoid,
    between,
    after,
    ee_near,
    export,
    holding,
    holding_rule,
    info,
    judge_confident,
    judge_unless_seen,
    keep_above,
    let_go_elsewhere,
    mentions,
    none,
    of,
    parse_count,
    pressed,
    reach,
    reach_above,
    released_at_rule,
    released_in,
    skill_stage,
    stage,
    steer_until_over,
    strip_article,
    warn,
)

# Steering target height above a keypoint (the demonstrated approach height), metres.
ABOVE_M = 0.04
# Pour pose: this far above the pour target's keypoint, metres.
POUR_ABOVE_M = 0.09
# The policy tips a bottle this much higher than POUR_ABOVE_M, metres (tip high, turn back low).
POUR_RISE_M = 0.03
# The pour stage steers an upright bottle up until within this of the tipping height, metres.
POUR_HIGH_SLACK_M = 0.01
# A tipped bottle is over the target within this distance of its centre (table plane), metres.
POUR_RADIUS_M = 0.05
# The pour stage stops steering this close to the target's centre (table plane), metres.
POUR_OVER_M = 0.03
# Wrist roll away from the grasp roll that counts as tipped, radians.
TIPPED_RAD = 1.05
# Wrist roll back within this of the grasp roll re-arms the pour, radians (upright by any
# bottle's standard).
UPRIGHT_RAD = 0.2
# A pour: the bottle held tipped over the target at least this long, seconds.
POUR_HELD_S = 0.25
# A press: the fingertip this far below the button's sighted top (past any button's actuation
# point, with a few mm to spare for the perceived top), metres.
PRESS_PAST_M = 0.016
# Over the button and armed, the press stage steers the fingertip this far below its sighted
# top (the demonstrated press), metres.
PRESS_PUSH_M = 0.02
# ... within this distance of its centre in the table plane (its radius), metres.
PRESS_RADIUS_M = 0.020
# The button's top is the mean of every sighting (i64::MAX in the Rust program).
BUTTON_SIGHTINGS = (1 << 63) - 1
# The press stage steers down through the button this close to its centre (table plane), metres.
PRESS_OVER_M = 0.015
# Presses in a row the arena policy was demonstrated.
DEMONSTRATED_PRESSES = 2
# The fingertip this far above the button's sighted top re-arms the press (past the highest
# re-arming height of the varied buttons), metres.
PRESS_REARM_M = 0.03
# After a press, until it re-arms, the stage steers the fingertip this far above the button's
# top, metres.
PRESS_LIFT_M = 0.04
# Returning to rest, the fingertip is kept this far above the button's top, metres.
CLEAR_OF_BUTTON_M = 0.05
# At rest: every sample of the window within this distance of where the arm started, metres.
REST_RADIUS_M = 0.02
# A held object's centre is this close to the end effector, metres.
GRASP_RADIUS_M = 0.035
# A held object has come up at least this far from where it lay, metres.
LIFTED_M = 0.03
# Picking, the target comes down to the grasp this close to the object (table plane), metres.
PICK_OVER_M = 0.03
# The grasp pose: this far above the object's keypoint, metres.
GRASP_AT_M = 0.0
GRASP_WEIGHT = 1.0
LOW_WEIGHT = 20.0
# Picking, the end effector is kept this far from the plan's other object, with this weight.
AVOID_M = 0.03
AVOID_WEIGHT = 100.0
# A released object is in a container this close to the opening's centre along x and y, metres.
CONTAINER_HALF_M = 0.04
# Let go further than this from the container's centre, an object has missed it, metres.
DROPPED_M = 0.065
# A resting object seen further than this from its averaged position has been moved, metres.
MOVED_M = 0.025
MAX_COUNT = 16
# The placeholder stage while no count is known yet.
READ_CARD = "read the card"
# The VLM's "done" counts only at this confidence or more.
MIN_VLM_CONFIDENCE = 0.5


def check_count(count):
    if count == 0 or count > MAX_COUNT:
        raise Err(f"count {count} is outside 1..={MAX_COUNT}")
    return count


def named(phrase, obs):
    """The longest keypoint name the phrase mentions (the last of equals, as Rust's
    `max_by_key`), else the phrase without its article."""
    best = None
    for name in mentions(phrase, obs.names()):
        if best is None or len(name) >= len(best):
            best = name
    return best if best is not None else strip_article(phrase)


def target_phrase(clause):
    """The pour target in "over the cookies twice": the phrase without its count."""
    words = []
    for w in clause.split():
        if parse_count(w) is not None or w == "times":
            break
        words.append(w)
    return strip_article(" ".join(words))


def rust_debug(text):
    """A string as Rust's `{:?}` writes it (for errors that read as the Rust program's)."""
    out = ['"']
    for c in text:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif c == "\r":
            out.append("\\r")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{{{ord(c):x}}}")
        else:
            out.append(c)
    out.append('"')
    return "".join(out)


def pour_plan(instruction, obs):
    text = instruction.strip().rstrip(".")
    first = None
    at = text.find("pour ")
    if at > 0:
        pre = text[:at]
        obj, container = between(pre, "put ", " in "), between(pre, " in ", ",")
        if obj is not None and container is not None:
            first = (named(obj, obs), named(container, obs))
    b = between(text, "pour ", " over ")
    if b is None:
        raise Err(f"no \"pour ... over\" in {rust_debug(instruction)}")
    bottle = named(b, obs)
    over_clause = between(text, " over ", ", then")
    if over_clause is None:
        over_clause = after(text, " over ")
    if over_clause is None:
        over_clause = ""
    count = parse_count(over_clause)
    if count is None and obs.cue is not None:
        count = parse_count(obs.cue)
    if count is None:
        raise Err(f"no pour count in {rust_debug(instruction)} nor on a cue card")
    count = check_count(count)
    if strip_article(over_clause).startswith("it"):
        if first is None:
            raise Err('"over it" without a container named before')
        over = first[1]
    else:
        phrase = target_phrase(over_clause)
        if not phrase:
            raise Err(f"no pour target in {rust_debug(over_clause)}")
        over = named(phrase, obs)
    rest = between(text, "then put ", "")
    final_phrase = after(rest, " in ") if rest is not None else None
    if final_phrase is None:
        raise Err(f"no final \"then put ... in ...\" in {rust_debug(instruction)}")
    finally_ = named(final_phrase, obs)

    plan = []
    if first is not None:
        obj, container = first
        plan.append(skill_stage(Pick(obj)).build())
        plan.append(skill_stage(PlaceIn(obj, container)).build())
    plan.append(skill_stage(Pick(bottle)).build())
    for n in range(1, count + 1):
        plan.append(skill_stage(Pour(n)).build())
    plan.append(skill_stage(PlaceIn(bottle, finally_)).build())
    memory = Memory(plan)
    memory.bind_number("pours", count)
    memory.bind_text("bottle", bottle)
    memory.bind_text("over", over)
    memory.bind_text("finally", finally_)
    if first is not None:
        memory.bind_text("first", first[0])
        memory.bind_text("first into", first[1])
    memory.set_counter("done", 0)
    return memory


def press_stages(count):
    """The press stages for `count` presses (each 1 of 1, no question: a press is a transient
    event one window shows whole), then back to rest."""
    plan = [skill_stage(Press(n)).without_question().vote(1, 1).build() for n in range(1, count + 1)]
    plan.append(skill_stage(Rest()).build())
    return plan


def press_plan(instruction, obs):
    if "press " not in instruction.lower():
        raise Err(
            f"not a counting instruction: {rust_debug(instruction)} "
            '(expected "pour ..." or "press ...")'
        )
    count = parse_count(instruction)
    if count is None and obs.cue is not None:
        count = parse_count(obs.cue)
    if count is not None:
        count = check_count(count)
    button = next((n for n in mentions(instruction, obs.names()) if "button" in n), "button")
    if count is not None:
        plan = press_stages(count)
    else:
        # No count yet: wait for the card (update builds the plan once it reads one).
        plan = [stage(READ_CARD, "").build()]
    memory = Memory(plan)
    if obs.cue is not None:
        memory.bind_text("cue", obs.cue.strip())
    if count is not None:
        memory.bind_number("presses", count)
    memory.bind_text("button", button)
    memory.set_counter("done", 0)
    return memory


def repetitions(memory):
    n = memory.number("pours")
    if n is None:
        n = memory.number("presses")
    return 0.0 if n is None else n


def fixture_of(memory, obs, role):
    name = memory.text(role)
    return None if name is None else memory.fixture(obs, name)


def fixture_bound(memory, evidence, role):
    name = memory.text(role)
    if name is None:
        return None
    p = memory.point(FIXTURE_PREFIX + name)
    if p is not None:
        return p
    k = evidence.keypoint(name)
    return None if k is None else k.position


def judged(rule, evidence, what):
    return judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)


def rust_float(x):
    """A float as Rust's `{}` writes it (3.0 as "3")."""
    return str(int(x)) if x == int(x) and abs(x) < 1e16 else repr(x)


@export
class Counting(Program):
    def init(self, instruction, obs):
        if "pour " in instruction.lower():
            memory = pour_plan(instruction, obs)
        else:
            memory = press_plan(instruction, obs)
        memory.bind_point("rest", obs.proprio.ee_position)
        observe(memory, obs)
        declare(memory)
        return memory

    def select(self, memory, obs, instruction):
        ee = obs.proprio.ee_position
        skill = memory.skill()
        term = None
        if isinstance(skill, Pick):
            obj = skill.object
            if obs.gripping(obj, GRASP_RADIUS_M):
                # In the gripper: the policy lifts on its own.
                return none()
            p = memory.resting_or_located(obs, obj)
            if p is None:
                return none()
            # Down to the grasp once over it, and never at the other object.
            grasp = approach_guarded(
                ee, p, ABOVE_M, GRASP_AT_M, PICK_OVER_M, GRASP_WEIGHT, LOW_WEIGHT
            )
            c = of(grasp)
            for role in ("first", "bottle"):
                other = memory.text(role)
                if other is None or other == obj:
                    continue
                spot = memory.seen(other)
                if spot is not None:
                    c = c + avoid(spot, AVOID_M).weighted(AVOID_WEIGHT)
            return c
        if isinstance(skill, PlaceIn):
            p = memory.fixture(obs, skill.container)
            term = None if p is None else reach_above(p, ABOVE_M)
        elif isinstance(skill, Pour):
            p = fixture_of(memory, obs, "over")
            if not memory.armed("pour"):
                # Still tipped from the pour before: held low over the target while it turns
                # back.
                term = None if p is None else reach_above(p, POUR_ABOVE_M)
            elif p is not None:
                # Upright: steered up to where the policy tips it. There the tilt is the
                # policy's.
                high = POUR_ABOVE_M + POUR_RISE_M
                up = ee.z >= p.z + high - POUR_HIGH_SLACK_M
                term = steer_until_over(ee, p, high, POUR_OVER_M)
                if term is None and not up:
                    term = reach_above(p, high)
        elif isinstance(skill, Press):
            p = fixture_of(memory, obs, "button")
            if p is None:
                term = None
            elif not memory.armed("press"):
                # Lifted clear after a press until the press re-arms.
                term = reach_above(p, PRESS_LIFT_M)
            else:
                # Over the button, then through it: past any button's actuation point.
                term = steer_until_over(ee, p, ABOVE_M, PRESS_OVER_M)
                if term is None:
                    term = reach_above(p, -PRESS_PUSH_M)
        elif isinstance(skill, Rest):
            # Back to rest, and never down onto the button again on the way.
            rest = memory.point("rest")
            if rest is None:
                return none()
            c = of(reach(rest))
            top = fixture_of(memory, obs, "button")
            if top is not None:
                c = c + keep_above(top.z + CLEAR_OF_BUTTON_M)
            return c
        return none() if term is None else of(term)

    def verify(self, memory, evidence):
        skill = memory.skill()
        if skill is None:
            return judged(True, evidence, "plan complete")
        if isinstance(skill, Pick):
            obj = skill.object
            rest = memory.seen(obj)
            rule = rest is not None and holding(evidence, obj, rest, LIFTED_M, GRASP_RADIUS_M)
            return judge_unless_seen(
                rule, evidence, f"holding the {obj}", MIN_VLM_CONFIDENCE, obj
            )
        if isinstance(skill, PlaceIn):
            obj, container = skill.object, skill.container
            opening = memory.point(FIXTURE_PREFIX + container)
            if opening is None:
                k = evidence.keypoint(container)
                opening = None if k is None else k.position
            rule = opening is not None and released_in(evidence, obj, opening, CONTAINER_HALF_M)
            return judged(rule, evidence, f"the {obj} let go over the {container}")
        if isinstance(skill, Pour):
            return judged(
                memory.latch("poured"),
                evidence,
                f"pour {skill.n} done (bottle held tipped over the target)",
            )
        if isinstance(skill, Press):
            rule = False
            if memory.armed("press"):
                top = fixture_bound(memory, evidence, "button")
                rule = top is not None and pressed(evidence, top, PRESS_PAST_M, PRESS_RADIUS_M)
            return judged(rule, evidence, f"button pressed (press {skill.n})")
        if isinstance(skill, Rest):
            rest = memory.point("rest")
            rule = rest is not None and evidence.proprio.all_within(rest, REST_RADIUS_M)
            return judged(rule, evidence, "the arm back at rest")
        return judged(False, evidence, "a stage this program does not know")

    def update(self, memory, event, obs):
        observe(memory, obs)
        # The card read late: now the plan can be built.
        if memory.stage_name() == READ_CARD and obs.cue is not None:
            count = parse_count(obs.cue)
            if count is not None:
                count = check_count(count)
                memory.set_plan(press_stages(count))
                memory.set_active(0)
                memory.bind_text("cue", obs.cue.strip())
                memory.bind_number("presses", count)
                declare(memory)
                return
        # Re-arm the latches from what the arm does now.
        roll = memory.number("grasp roll")
        roll = 0.0 if roll is None else roll
        tilt = abs(obs.proprio.wrist_roll() - roll)
        memory.rearm_when("pour", tilt < UPRIGHT_RAD)
        top = fixture_of(memory, obs, "button")
        if top is not None:
            memory.rearm_when("press", obs.proprio.ee_position.z > top.z + PRESS_REARM_M)
        skill = memory.skill()
        # Presses past the two demonstrated get the first press's words.
        if isinstance(skill, Press) and skill.n > DEMONSTRATED_PRESSES:
            set_instruction(memory, Press(1).instruction())
        if isinstance(skill, Pour):
            bottle, finally_ = memory.text("bottle"), memory.text("finally")
            if not memory.armed("pour") and bottle is not None and finally_ is not None:
                # Still tipped: the demonstrated next step's words turn the bottle back.
                wanted = PlaceIn(bottle, finally_).instruction()
            else:
                wanted = Pour(skill.n).instruction()
            set_instruction(memory, wanted)
            # A pour: the bottle tipped over the target at the ends of control steps for long
            # enough.
            ee = obs.proprio.ee_position
            o = fixture_of(memory, obs, "over")
            over_target = o is not None and ee.distance_xy(o) <= POUR_RADIUS_M and ee.z > o.z
            since = memory.number("tipped since")
            if tilt > TIPPED_RAD and over_target and memory.armed("pour"):
                if since is not None and since >= 0.0:
                    if obs.time_s - since >= POUR_HELD_S:
                        memory.set_latch("poured", True)
                        memory.disarm("pour")
                        memory.bind_number("tipped since", -1.0)
                        info(f"pour {skill.n} seen")
                else:
                    memory.bind_number("tipped since", obs.time_s)
            elif since is not None and since >= 0.0:
                memory.bind_number("tipped since", -1.0)
        if event:
            if isinstance(skill, Pick) and memory.text("bottle") == skill.object:
                memory.bind_number("grasp roll", obs.proprio.wrist_roll())
            elif isinstance(skill, Pour):
                done = memory.increment("done")
                memory.set_latch("poured", False)
                memory.disarm("pour")
                info(f"repetition {done} of {rust_float(repetitions(memory))}")
            elif isinstance(skill, Press):
                done = memory.increment("done")
                memory.disarm("press")
                info(f"repetition {done} of {rust_float(repetitions(memory))}")
            memory.advance()
        elif isinstance(skill, PlaceIn):
            obj, container = skill.object, skill.container
            c = memory.fixture(obs, container)
            if (
                c is not None
                and let_go_elsewhere(obs, obj, c, DROPPED_M, GRASP_RADIUS_M)
                and memory.repick(obj)
            ):
                warn(f"the {obj} was let go outside the {container}: pick it again")
        declare(memory)


def set_instruction(memory, wanted):
    """The active stage's sub-instruction, written back only when it changes."""
    s = memory.stage()
    if s is not None and s.instruction != wanted:
        memory.plan_mut()[memory.active].instruction = wanted


def declare(memory):
    """Each stage's declared rule, from what the memory knows (as the Rust program's
    `Counting::declare`)."""

    def rule_for(memory, skill):
        if isinstance(skill, Pick):
            if memory.seen(skill.object) is None:
                return None
            return holding_rule(skill.object, memory.jaw_shut_at(), LIFTED_M, GRASP_RADIUS_M)
        if isinstance(skill, PlaceIn):
            if memory.point(FIXTURE_PREFIX + skill.container) is None:
                return None
            return released_at_rule(skill.container, ABOVE_M, CONTAINER_HALF_M)
        if isinstance(skill, Rest):
            rest = memory.point("rest")
            return None if rest is None else [ee_near(rest, REST_RADIUS_M)]
        return None

    memory.declare_rules(rule_for, (Pick, PlaceIn, Rest))


def observe(memory, obs):
    """Fold this observation into what the memory knows: the fixtures' averaged positions and
    where the objects to pick rest."""
    memory.track_grasp(obs)
    # The roles' names are read from the bindings at once (`memory.text` each, as the Rust
    # program does, is a Python call apiece: this runs at every control step). Tracking binds
    # only `jaw shut at`, `at ...` and `seen ...` names, never a role, so reading first changes
    # nothing.
    bound = memory.bindings
    fixtures = [bound.get(role) for role in ("over", "finally", "first into")]
    for f in fixtures:
        if isinstance(f, str):
            memory.track_fixture(obs, f)
    button = bound.get("button")
    if isinstance(button, str):
        memory.track_fixture(obs, button, BUTTON_SIGHTINGS)
    objects = [bound.get(role) for role in ("first", "bottle")]
    for o in objects:
        if isinstance(o, str):
            memory.track_resting(obs, o, GRASP_RADIUS_M, MOVED_M)
