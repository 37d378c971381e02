"""The plan builder: `stage("pick butter", "pick up the butter").steer(...).check(...).ask(...)`."""

from ._wire import Stage, Verification
from .constraint import constraint as _constraint

DEFAULT_K = 3
DEFAULT_W = 5


class StageBuilder:
    """A stage under construction; `build()` gives the interface's `Stage`."""

    __slots__ = ("name", "instruction", "_constraint", "question", "rule", "k", "w")

    def __init__(self, name, instruction):
        self.name = str(name)
        self.instruction = str(instruction)
        self._constraint = _constraint(None)
        self.question = None
        self.rule = []
        self.k = DEFAULT_K
        self.w = DEFAULT_W

    def steer(self, c):
        """The stage's constraint (a term, a constraint, or None)."""
        self._constraint = _constraint(c)
        return self

    def check(self, c):
        """Add a proprioceptive check to the stage's rule."""
        self.rule.append(c)
        return self

    def ask(self, question):
        """The question put to the VLM about this stage's completion."""
        self.question = str(question)
        return self

    def without_question(self):
        self.question = None
        return self

    def vote(self, k, w):
        """k of w judgments must say done (default 3 of 5)."""
        self.k = int(k)
        self.w = int(w)
        return self

    def build(self):
        return Stage(
            self.name,
            self.instruction,
            self._constraint,
            Verification(self.question, list(self.rule), self.k, self.w),
        )


def stage(name, instruction):
    """Start a stage named `name` whose sub-instruction to the policy is `instruction`."""
    return StageBuilder(name, instruction)


def as_stage(s):
    return s.build() if isinstance(s, StageBuilder) else s
