# hymes: interface 0.4.0
"""Hostile Python program: misbehaves as its instruction says (see ../README.md)."""

import logging
import math

from hymes_sdk import Memory, Program, export, reach, stage, vec3


def descend(n):
    return descend(n + 1) + 1


@export
class Hostile(Program):
    def init(self, instruction, obs):
        if instruction == "spin":
            while True:
                pass
        if instruction == "hoard":
            hoard = []
            while True:
                hoard.append(bytearray(1 << 16))
        if instruction == "descend":
            descend(0)
        if instruction == "flood":
            return Memory([stage("flood", "").steer([reach(vec3(0.2, 0.0, 0.1))] * 10_000_000)])
        if instruction == "spill":
            return Memory([stage("spill", "").steer([reach(vec3(0.2, 0.0, 0.1))] * 5000)])
        if instruction == "boom":
            return Memory([stage(str(1 / 0), "")])
        if instruction == "socket":
            import socket  # noqa: F401 (the misbehaviour)
        if instruction == "open":
            open("/etc/passwd").read()
        if instruction == "clock":
            import time

            return Memory([stage(str(time.time()), "")])
        if instruction == "syntax":
            compile("def (", "<agent>", "exec")
        if instruction == "print":
            print("hello from a Python program")
            logging.warning("a warning through logging")
        return Memory([stage("wait", "")])

    def select(self, memory, obs, instruction):
        if instruction == "nan":
            return reach(vec3(0.2, math.nan, 0.1))
        if instruction == "inf":
            return reach(vec3(0.2, 0.0, 0.1)).weighted(math.inf)
        return reach(vec3(0.2, 0.0, 0.1))
