"""feetech-cli's STS3215 bus model on a pseudo-terminal, for hymes's driver tests.

feetech-cli (PyPI, MIT) ships an in-memory model of a Feetech bus (``feetech_cli.simulator``): the
control table, the EEPROM lock, the homing-offset wrap, torque-gated goal -> present position. It is
a serial-port lookalike object, not a device. This bridge puts it behind a pty: it reads instruction
packets from the pty master, hands each whole packet to the model and writes the model's status
packets back, so any serial client (hymes-feetech, the official SDK ``scservo_sdk``) can open the
pty's slave path as it would a USB adapter.

    python bridge.py [--ids 1,2,3,4,5,6]

The first stdout line is ``pty <path>``. Then stdin takes one control line at a time, each
acknowledged with ``ok <line>`` on stdout (so a test knows it took effect):

    silent          stop answering (a bus that went quiet: unplugged, powered off)
    answer          answer again
    corrupt N       corrupt the checksum of the next N status packets (0 stops)
    set ID NAME V   store register NAME of servo ID directly (e.g. `set 3 present_position 100`)
    quit            exit (so does end of stdin)
"""

import argparse
import os
import select
import sys
import tty

from feetech_cli.simulator import SimulatedBus, SimulatedServo


class Faults:
    """What the bridge does to the model's answers."""

    def __init__(self):
        self.silent = False
        self.corrupt = 0


def take_packet(buffer):
    """Split the first whole instruction packet off ``buffer``.

    Returns the packet, or None when more bytes are needed. Bytes before a header are dropped.
    """
    while True:
        start = buffer.find(b"\xff\xff")
        if start < 0:
            # Keep a trailing 0xFF: it may be the first byte of a header.
            del buffer[: max(0, len(buffer) - 1)]
            return None
        del buffer[:start]
        if len(buffer) < 4:
            return None
        if buffer[2] == 0xFF:
            # FF FF FF: the header starts one byte later.
            del buffer[:1]
            continue
        total = 4 + buffer[3]
        if len(buffer) < total:
            return None
        packet = bytes(buffer[:total])
        del buffer[:total]
        return packet


def corrupt_checksums(answer, faults):
    """Flip the checksum byte of each status packet in ``answer`` while ``faults.corrupt`` lasts."""
    out = bytearray(answer)
    at = 0
    while at + 4 <= len(out) and faults.corrupt > 0:
        end = at + 4 + out[at + 3]
        if end > len(out):
            break
        out[end - 1] ^= 0xFF
        faults.corrupt -= 1
        at = end
    return bytes(out)


def control(line, bus, faults):
    """Apply one control line; False to stop."""
    words = line.split()
    if not words:
        return True
    if words[0] == "quit":
        return False
    if words[0] == "silent":
        faults.silent = True
    elif words[0] == "answer":
        faults.silent = False
    elif words[0] == "corrupt" and len(words) == 2:
        faults.corrupt = int(words[1])
    elif words[0] == "set" and len(words) == 4:
        servo_id, name, value = int(words[1]), words[2], int(words[3])
        for servo in bus.servos:
            if servo.servo_id == servo_id:
                servo._store(name, value)
                if name == "present_position":
                    servo.raw_position = (value + servo.homing_offset) % 4096
    else:
        print(f"error unknown control line {line.strip()!r}", flush=True)
        return True
    print(f"ok {line.strip()}", flush=True)
    return True


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ids", default="1,2,3,4,5,6", help="servo ids on the bus")
    args = parser.parse_args()
    ids = [int(i) for i in args.ids.split(",") if i]
    bus = SimulatedBus([SimulatedServo(i) for i in ids], port="pty")
    master, slave = os.openpty()
    # Raw: no echo, no line discipline turning 0x0D into 0x0A. The bridge keeps the slave open so
    # that a client closing it does not hang up the master.
    tty.setraw(slave)
    print(f"pty {os.ttyname(slave)}", flush=True)
    faults = Faults()
    pending = bytearray()
    stdin = sys.stdin.fileno()
    while True:
        ready, _, _ = select.select([master, stdin], [], [])
        if stdin in ready:
            line = sys.stdin.readline()
            if not line or not control(line, bus, faults):
                break
        if master in ready:
            try:
                pending.extend(os.read(master, 4096))
            except OSError:
                continue
            while (packet := take_packet(pending)) is not None:
                bus.reset_input_buffer()
                bus.write(packet)
                answer = bus.read(4096)
                if faults.silent or not answer:
                    continue
                os.write(master, corrupt_checksums(answer, faults))
    os.close(master)
    os.close(slave)


if __name__ == "__main__":
    main()
