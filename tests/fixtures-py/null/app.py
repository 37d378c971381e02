# hymes: interface 0.4.0
# hymes: world memory-program
"""The null program, on the bindings alone (no SDK): each call returns at once. What it costs is
what any Python program pays before its own code runs: componentize-py turning the call's
arguments into dataclasses and the answer back (BENCHMARKS.md, "Python programs")."""

from wit_world import exports
from wit_world.imports import types

NONE = types.Constraint([], None)
NO = types.Judgment(False, False, "null")


class Program(exports.Program):
    active = 0

    def init(self, instruction, names, observation):
        return types.Memory([], 0, [], [], [])

    def select(self, sync, observation):
        if sync.memory is not None:
            Program.active = sync.memory.active
        return NONE

    def verify(self, sync, evidence):
        if sync.memory is not None:
            Program.active = sync.memory.active
        return NO

    def update(self, sync, event, observation):
        if sync.memory is not None:
            Program.active = sync.memory.active
        return types.MemoryPatch(Program.active, None, None, None, None)
