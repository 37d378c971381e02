# hymes: interface 0.4.0
"""Press a button as many times as the instruction says, counting presses in memory.

    hymes build sdk/python/examples/press -o target/press.wasm
    hymes check target/press.wasm
    hymes run --task real-button-count --program target/press.wasm --episodes 2
"""

from hymes_sdk import Err, Memory, Program, ee_below, export, parse_count, reach, stage


@export
class PressN(Program):
    def init(self, instruction, obs):
        n = parse_count(instruction)
        if n is None:
            raise Err("no count in the instruction")
        press = (
            stage("press", "press the button")
            .steer(reach("button").on_last())
            .check(ee_below(0.03))
            .ask("Is the button pressed down?")
        )
        memory = Memory([press.build() for _ in range(n)])
        memory.set_counter("target", n)
        return memory

    def update(self, memory, event, obs):
        if event:
            memory.increment("presses")
            memory.advance()
