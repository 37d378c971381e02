# hymes: interface 0.4.0
"""Determinism: a program that reads Python's sources of run-to-run variation (`random`, string
hashing, set order) and keeps what it read in memory. Under `--stub-wasi` the seeds are fixed
when the component is built, so every instance and every run of one component reads the same."""

import random

from hymes_sdk import Memory, Program, export, stage


@export
class Determinism(Program):
    def init(self, instruction, obs):
        memory = Memory([stage("wait", "")])
        memory.bind_number("random", random.random())
        memory.bind_number("hash", float(hash("hymes") % 1_000_003))
        memory.bind_text("set order", ",".join(sorted({"b", "a", "c"}, key=lambda s: hash(s))))
        return memory

    def update(self, memory, event, obs):
        memory.bind_number("random", random.random())
        memory.set_counter("steps", memory.counter("steps") + 1)
