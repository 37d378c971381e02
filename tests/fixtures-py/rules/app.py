# hymes: interface 0.4.0
"""Rules: the Python SDK's declarable rules split by source as the Rust SDK's are (step for step
sdk/src/skills.rs's `declared_rules_keep_perceived_positions_out_of_their_proprio_part`): the jaw
tracked since it shut (`Memory.track_grasp`, `jaw_shut_at`), `holding_rule`, `released_at_rule`,
`source` and `rule_parts`. `init` runs the checks inside the sandbox and refuses the call naming
the first that fails; a memory back is every check passed."""

from hymes_sdk import (
    CheckSource,
    Err,
    Keypoint,
    Memory,
    Observation,
    Pick,
    Program,
    Proprio,
    export,
    holding_rule,
    released_at_rule,
    rule_parts,
    skill_stage,
    source,
    vec3,
    wire,
)


def sample(ee, gripper):
    return Proprio([0.0] * 5, ee, gripper)


def scene(ee, gripper, keypoints=()):
    names = [k.name for k in keypoints]
    index = {n: i for i, n in enumerate(names)}
    return Observation(1, 0.0, sample(ee, gripper), list(keypoints), names, index)


def expect(got, want, what):
    if got != want:
        raise Err(f"{what}: got {got!r}, want {want!r}")


def run_checks():
    memory = Memory([skill_stage(Pick("butter")).build()])
    none_seen = scene(vec3(0, 0, 0), 0.9)
    grasp = vec3(0.2, 0.1, 0.02)
    memory.track_grasp(scene(grasp.raised(0.05), 0.9))
    expect(memory.jaw_shut_at(), None, "open: no grasp on")
    rule = holding_rule("butter", memory.jaw_shut_at(), 0.03, 0.035)
    lifted = sample(grasp.raised(0.05), 0.1)
    expect(rule_parts(rule, lifted, none_seen)[0], False, "no grasp seen yet: the proprio part")
    memory.track_grasp(scene(grasp, 0.1))
    expect(memory.jaw_shut_at(), grasp, "shut here")
    memory.track_grasp(scene(grasp.raised(0.05), 0.1))
    expect(memory.jaw_shut_at(), grasp, "still the grasp pose")
    rule = holding_rule("butter", memory.jaw_shut_at(), 0.03, 0.035)
    # The proprio part is decided by the arm alone, with no keypoint reported at all.
    expect(rule_parts(rule, lifted, none_seen), (True, False), "lifted, no butter seen")
    low = sample(grasp.raised(0.01), 0.1)
    expect(rule_parts(rule, low, none_seen)[0], False, "not lifted")
    butter = scene(grasp, 0.1, [Keypoint("butter", grasp.raised(0.05), True, 1.0)])
    expect(rule_parts(rule, lifted, butter), (True, True), "lifted, the butter in the jaw")
    memory.track_grasp(scene(grasp, 0.9))
    expect(memory.jaw_shut_at(), None, "let go")

    place = released_at_rule("basket", 0.04, 0.04)
    no_keypoint = released_at_rule(None, 0.04, 0.025)
    for r in (rule, place, no_keypoint):
        for c in r:
            if isinstance(c, wire.ProprioCheck_EeNear):
                expect(type(c.value.target), wire.Target_Keypoint, "a distance names its keypoint")
                expect(source(c), CheckSource.PERCEPTION, "a distance to a keypoint's source")
            else:
                expect(source(c), CheckSource.PROPRIO, f"{c!r}'s source")
    to_point = wire.ProprioCheck_EeNear(wire.Via(wire.Target_Point(grasp), 0.02))
    expect(source(to_point), CheckSource.PROPRIO, "a distance to a fixed point's source")
    open_ = sample(vec3(0.3, -0.2, 0.1), 0.9)
    expect(rule_parts(place, open_, none_seen), (True, False), "let go, no basket seen")
    expect(rule_parts(no_keypoint, open_, none_seen), (True, None), "let go, no keypoint to name")
    return memory


@export
class Rules(Program):
    def init(self, instruction, obs):
        return run_checks()
