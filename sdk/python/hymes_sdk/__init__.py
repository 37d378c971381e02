"""hymes_sdk: write a hymes memory program in Python.

A hymes program is the paper's P = (C, V, U): it picks a differentiable constraint for the active
stage (`select`), judges whether that stage is complete (`verify`) and updates the symbolic memory
(`update`); `init` builds the plan. `hymes build <dir>` turns a folder with an `app.py` into a
WebAssembly component (componentize-py, `--stub-wasi`: no files, sockets, clocks or entropy).

    from hymes_sdk import *

    @export
    class PressN(Program):
        def init(self, instruction, obs):
            n = parse_count(instruction)
            if n is None:
                raise Err("no count in the instruction")
            press = (stage("press", "press the button")
                     .steer(reach("button").on_last())
                     .check(ee_below(0.03))
                     .ask("Is the button pressed down?"))
            memory = Memory([press.build() for _ in range(n)])
            memory.set_counter("target", n)
            return memory

        def update(self, memory, event, obs):
            if event:
                memory.increment("presses")
                memory.advance()

`select` defaults to the active stage's constraint, `verify` to the stage's verification rule (its
checks OR the VLM's verdict, eq. 10), `update` to advancing on the event, `reward` to none. Raise
`Err("why")` to refuse a call with a plain message; any other exception becomes the call's error
with its traceback. `print` and `logging` go to the host's log. See sdk/python/README.md.
"""

from . import sandbox as _sandbox

_sandbox.guard()

from ._glue import export  # noqa: E402
from ._wire import (  # noqa: E402
    WRIST_ROLL,
    Constraint,
    Err,
    Judgment,
    Level,
    Proprio,
    Stage,
    Term,
    Vec3,
    Verification,
    vec3,
    wire,
)
from .constraint import avoid, gripper, keep_above, none, of, reach, via  # noqa: E402
from .log import debug, error, info, warn  # noqa: E402
from .memory import FIXTURE_PREFIX, FIXTURE_SAMPLES, SEEN_PREFIX, Memory  # noqa: E402
from .plan import DEFAULT_K, DEFAULT_W, StageBuilder, stage  # noqa: E402
from .scene import Evidence, Keypoint, Observation, nearest  # noqa: E402
from .skills import (  # noqa: E402
    BESIDE_M,
    GRIPPER_RELEASED,
    GRIPPER_SHUT,
    JAW_SHUT_AT,
    REST_STAGE,
    Close,
    Lift,
    Open,
    Other,
    Pick,
    PickAgain,
    PlaceIn,
    PlaceWhere,
    Pour,
    Press,
    PutBack,
    Rest,
    Skill,
    approach,
    approach_guarded,
    approach_weighted,
    holding,
    holding_rule,
    let_go_elsewhere,
    pressed,
    reach_above,
    released_at_rule,
    released_in,
    resting_near,
    skill_stage,
    steer_until_over,
    tipped,
    travel,
)
from .text import after, between, mentions, parse_count, split_list, strip_article  # noqa: E402
from .verify import (  # noqa: E402
    CheckSource,
    check,
    ee_above,
    ee_below,
    ee_near,
    gripper_above,
    gripper_below,
    judge,
    judge_confident,
    judge_rule,
    judge_unless_seen,
    rule_parts,
    source,
    vote,
)

GripperState = wire.GripperState


class Program:
    """A memory program: subclass it, override what you need, decorate it with `@export`.

    One instance serves every call of a component instance; keep nothing in it that is not in
    the memory (the host may start a fresh instance after a failed call)."""

    def init(self, instruction, obs):
        """s_1 = Init(l, o_1): return the first `Memory`."""
        raise Err("this program does not implement init")

    def select(self, memory, obs, instruction):
        """R_t = C(s_t, o_t, l): a `Constraint`, a `Term` or None (do not steer). Default: the
        active stage's constraint."""
        s = memory.stage()
        return s.constraint if s is not None else none()

    def verify(self, memory, evidence):
        """d_r = V(o_W, a_W; s_t): a `Judgment`. Default: the active stage's rule (`judge`)."""
        s = memory.stage()
        if s is None:
            return Judgment(True, True, "plan complete")
        return judge(s.verify, evidence)

    def update(self, memory, event, obs):
        """s_{t+1} = U(s_t, e_t, o_t): write the changes into `memory`. Default: advance on the
        event."""
        if event:
            memory.advance()

    def reward(self, key, params, trajectory):
        """A custom differentiable reward (a `wire.RewardValue`). Default: none supplied."""
        raise Err(f"this program supplies no reward (asked for {key!r})")


__all__ = [n for n in dir() if not n.startswith("_")]
