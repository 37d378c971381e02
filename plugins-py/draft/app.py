# hymes: interface 0.4.0
"""A first draft P(0) in Python, for an agent (`hymes learn`) or a person to start from.

It reads the instruction as a list of the arena's primitive stages (the `Skill` grammar: "pick X",
"place X in C", "pour N", "press N", "return to rest"), steers a few centimetres above what each
stage is about, judges each stage by a proprioceptive rule OR a confident VLM verdict, and counts
repetitions in memory. It knows nothing task-specific: no averaged fixtures, no re-arming latches
beyond the press, no recovery from a drop. Refine it (plugins-py/counting is the counting family
refined; plugins/README.md says what each refinement bought), and keep to EVALUATION.md: name
only what perception has reported, take thresholds from the robot and the task.

    hymes build plugins-py/draft -o target/draft.wasm
    hymes run --task real-button-count --program target/draft.wasm --episodes 2 --seed 10000
"""

from hymes_sdk import (
    Err,
    Memory,
    Other,
    Pick,
    PlaceIn,
    Pour,
    Press,
    Program,
    Rest,
    after,
    between,
    export,
    holding,
    judge_confident,
    mentions,
    none,
    parse_count,
    pressed,
    reach,
    reach_above,
    released_in,
    skill_stage,
    split_list,
    strip_article,
)

# Steering height above a keypoint, metres (the arena policy's demonstrated approach height).
ABOVE_M = 0.04
# A held object's centre is this close to the tool point, metres.
GRASP_RADIUS_M = 0.035
# A held object has come up at least this far, metres.
LIFTED_M = 0.03
# A released object lies within this of the container's centre along x and y, metres.
CONTAINER_HALF_M = 0.04
# A press: the fingertip this far below the button's top, within this of its centre, metres.
PRESS_DEPTH_M = 0.010
PRESS_RADIUS_M = 0.020
# The fingertip this far above the button re-arms the press, metres.
PRESS_REARM_M = 0.025
# Back at rest: within this of where the arm started, metres.
REST_RADIUS_M = 0.02
# A VLM "done" counts from this confidence on.
MIN_VLM_CONFIDENCE = 0.5
MAX_COUNT = 16
READ_CARD = "read the card"


def press_plan(count):
    if not 1 <= count <= MAX_COUNT:
        raise Err(f"press count {count} is outside 1..{MAX_COUNT}")
    return [Press(n) for n in range(1, count + 1)] + [Rest()]


def name_in(phrase, obs):
    """The scene name a phrase mentions (the longest), else the phrase without its article."""
    found = sorted(mentions(phrase, obs.names()), key=len)
    return found[-1] if found else strip_article(phrase)


def plan_for(instruction, obs):
    """The stages the instruction asks for, and the roles it names ("over": the pour target)."""
    text = instruction.strip().rstrip(".")
    lower = text.lower()
    count = parse_count(text) or (parse_count(obs.cue) if obs.cue else None)
    if "press " in lower:
        if count is None:
            # No count yet: wait for a cue card (update plans once it reads one).
            return [Other(READ_CARD)], {"button": "button"}
        return press_plan(count), {"button": "button"}
    if "pour " in lower:
        bottle = between(text, "pour ", " over ")
        final = after(text, "then put ")
        if bottle is None or final is None or count is None:
            raise Err(f"expected \"pour X over Y N times, then put X in Z\", got {instruction!r}")
        bottle = name_in(bottle, obs)
        container = name_in(after(final, " in ") or final, obs)
        clause = between(text, " over ", ", then") or ""
        words = []
        for w in clause.split():
            if parse_count(w) is not None or w == "times":
                break
            words.append(w)
        plan = [Pick(bottle)] + [Pour(n) for n in range(1, count + 1)] + [PlaceIn(bottle, container)]
        return plan, {"over": name_in(" ".join(words), obs)}
    objects = between(text, "put ", " in ") or between(text, "move ", " to ")
    place = after(text, " in ") or after(text, " to ")
    if objects is None or place is None:
        raise Err(f"cannot read a plan from {instruction!r}")
    container = name_in(place, obs)
    skills = []
    for obj in split_list(objects):
        obj = name_in(obj, obs)
        skills += [Pick(obj), PlaceIn(obj, container)]
    return skills, {}


@export
class Draft(Program):
    def init(self, instruction, obs):
        skills, roles = plan_for(instruction, obs)
        memory = Memory([skill_stage(s).build() for s in skills])
        for role, name in roles.items():
            memory.bind_text(role, name)
        memory.bind_point("rest", obs.proprio.ee_position)
        memory.set_counter("done", 0)
        for name in obs.names():
            if obs.sees(name):
                memory.remember_position(obs, name)
        return memory

    def select(self, memory, obs, instruction):
        skill = memory.skill()
        if isinstance(skill, Pick):
            p = memory.locate(obs, skill.object)
            return none() if p is None else reach_above(p, ABOVE_M)
        if isinstance(skill, PlaceIn):
            p = memory.locate(obs, skill.container)
            return none() if p is None else reach_above(p, ABOVE_M)
        if isinstance(skill, (Pour, Press)):
            # Over the target (the button, or what to pour over); the motion is the policy's.
            target = memory.text("button" if isinstance(skill, Press) else "over")
            p = None if target is None else memory.locate(obs, target)
            return none() if p is None else reach_above(p, ABOVE_M)
        if isinstance(skill, Rest):
            rest = memory.point("rest")
            return none() if rest is None else reach(rest)
        return none()

    def verify(self, memory, evidence):
        skill = memory.skill()
        if skill is None:
            return judge_confident(True, evidence, "plan complete", MIN_VLM_CONFIDENCE)
        rule = False
        if isinstance(skill, Pick):
            rest = memory.seen(skill.object)
            rule = rest is not None and holding(
                evidence, skill.object, rest, LIFTED_M, GRASP_RADIUS_M
            )
        elif isinstance(skill, PlaceIn):
            k = evidence.keypoint(skill.container)
            rule = k is not None and released_in(
                evidence, skill.object, k.position, CONTAINER_HALF_M
            )
        elif isinstance(skill, Press):
            k = evidence.keypoint("button")
            rule = (
                memory.armed("press")
                and k is not None
                and pressed(evidence, k.position, PRESS_DEPTH_M, PRESS_RADIUS_M)
            )
        elif isinstance(skill, Rest):
            rest = memory.point("rest")
            latest = evidence.latest()
            rule = rest is not None and latest is not None and latest.ee_position.distance(
                rest
            ) <= REST_RADIUS_M
        return judge_confident(rule, evidence, skill.name(), MIN_VLM_CONFIDENCE)

    def update(self, memory, event, obs):
        if memory.stage_name() == READ_CARD and obs.cue and parse_count(obs.cue) is not None:
            memory.set_plan([skill_stage(s).build() for s in press_plan(parse_count(obs.cue))])
            memory.set_active(0)
            return
        button = obs.position("button")
        if button is not None:
            memory.rearm_when("press", obs.proprio.ee_position.z > button.z + PRESS_REARM_M)
        if event:
            skill = memory.skill()
            if isinstance(skill, (Pour, Press)):
                memory.increment("done")
            if isinstance(skill, Press):
                memory.disarm("press")
            memory.advance()

