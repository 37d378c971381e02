"""What turns a `hymes_sdk.Program` into the component's exports.

The interface (`hymes:program@0.4.0`, as 0.2.0 and 0.3.0) asks a program to keep a copy of the
host's memory, keypoint names and instruction, and sends only what changed (`sync`); `update`
answers with a `memory-patch` of the parts it wrote. `Held` is that copy.

Every export is wrapped: an exception becomes the call's `Err` with its type, message and
traceback (the host reports it as the program's error), never a trap; `print`/`logging` output
goes to the host's log, flushed at the end of each call.
"""

import traceback

from ._wire import Err, wire
from . import log, sandbox

_stdout, _stderr = log.stdout, log.stderr
from .memory import Memory
from .scene import Evidence, Observation

#: The host refuses an error longer than this (`Limits::max_error_bytes`); a traceback is cut to
#: fit, keeping the exception and the innermost frames.
MAX_ERROR_BYTES = 1024


class Held:
    """What the host last gave this instance."""

    __slots__ = ("memory", "names", "index", "instruction")

    def __init__(self):
        self.memory = None
        self.names = []
        self.index = {}
        self.instruction = ""

    def set_names(self, names):
        self.names = names
        self.index = {n: i for i, n in enumerate(names)}

    def take(self, sync):
        """Keep what `sync` sends (each call: most send nothing)."""
        if sync.memory is not None:
            self.memory = Memory.from_wire(sync.memory)
        if sync.names is not None:
            self.set_names(sync.names)
        if sync.instruction is not None:
            self.instruction = sync.instruction

    def _keypoints(self, sightings):
        """The call's keypoints, checked against the names (0.4.0's columns, or 0.2.0 and 0.3.0's
        list of records)."""
        n = len(self.names)
        if isinstance(sightings, list):
            if len(sightings) != n:
                raise Err(f"{len(sightings)} keypoints for {n} keypoint names")
        elif (
            len(sightings.visible) != n
            or len(sightings.confidence) != 4 * n
            or len(sightings.positions) != 24 * n
        ):
            raise Err(
                f"sightings of {len(sightings.positions)} position bytes, "
                f"{len(sightings.visible)} visibilities and {len(sightings.confidence)} "
                f"confidence bytes for {n} keypoint names"
            )
        return sightings

    def observation(self, o):
        k = self._keypoints(o.keypoints)
        return Observation(o.step, o.time_s, o.proprio, k, self.names, self.index, o.cue)

    def evidence(self, e):
        k = self._keypoints(e.keypoints)
        return Evidence(e.step, e.proprio, e.chunks, k, self.names, self.index, e.vlm)

    def the_memory(self):
        if self.memory is None:
            raise Err("the host sent no memory (init was not called)")
        return self.memory


def _utf8_cut(text, limit):
    data = text.encode("utf-8")
    if len(data) <= limit:
        return text
    return data[:limit].decode("utf-8", "ignore")


def _escaped_size(text):
    """Bytes `text` takes once the host has escaped it (a newline or tab is two)."""
    return len(text.encode("utf-8")) + text.count("\n") + text.count("\t") + text.count("\r")


def describe(exc):
    """An exception as the call's error: `Type: message`, then the traceback's innermost part,
    within `MAX_ERROR_BYTES` as the host counts them (it escapes newlines, and cuts the tail of a
    longer error: the innermost frames, the ones that matter)."""
    head = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    frames = traceback.format_tb(exc.__traceback__)
    # The wrapper's own frame says nothing about the program.
    frames = [f for f in frames if "hymes_sdk/_glue.py" not in f]
    head = _utf8_cut(head, MAX_ERROR_BYTES // 2)
    budget = MAX_ERROR_BYTES - _escaped_size(head) - 48
    kept = []
    for frame in reversed(frames):
        size = _escaped_size(frame)
        if size > budget:
            break
        kept.append(frame)
        budget -= size
    kept.reverse()
    if not kept:
        return head
    cut = "" if len(kept) == len(frames) else "  ...\n"
    return head + "\nTraceback (innermost last):\n" + cut + "".join(kept).rstrip()


def _failed(exc):
    if isinstance(exc, Err):
        message = exc.value if isinstance(exc.value, str) else repr(exc.value)
        return Err(_utf8_cut(message, MAX_ERROR_BYTES))
    return Err(describe(exc))


class Exports:
    """The `program` export over a `hymes_sdk.Program` instance."""

    def __init__(self, program):
        self.program = program
        self.held = Held()

    def init(self, instruction, names, observation):
        try:
            held = Held()
            held.set_names(names)
            held.instruction = instruction
            self.held = held
            obs = held.observation(observation)
            memory = self.program.init(instruction, obs)
            if not isinstance(memory, Memory):
                raise TypeError(f"init returned {type(memory).__name__}, not a hymes_sdk.Memory")
            memory._written = 0
            held.memory = memory
            return memory.to_wire()
        except BaseException as e:  # noqa: BLE001 (every failure is the call's error)
            raise _failed(e) from None
        finally:
            if _stdout.pending or _stderr.pending:
                log.flush()

    def select(self, sync, observation):
        try:
            held = self.held
            if sync.memory is not None or sync.names is not None or sync.instruction is not None:
                held.take(sync)
            obs = held.observation(observation)
            c = self.program.select(held.the_memory(), obs, held.instruction)
            if c is None:
                return wire.Constraint([], None)
            if isinstance(c, wire.Term):
                return wire.Constraint([c], None)
            if not isinstance(c, wire.Constraint):
                raise TypeError(f"select returned {type(c).__name__}, not a Constraint")
            return c
        except BaseException as e:  # noqa: BLE001
            raise _failed(e) from None
        finally:
            if _stdout.pending or _stderr.pending:
                log.flush()

    def verify(self, sync, evidence):
        try:
            held = self.held
            if sync.memory is not None or sync.names is not None or sync.instruction is not None:
                held.take(sync)
            ev = held.evidence(evidence)
            j = self.program.verify(held.the_memory(), ev)
            if not isinstance(j, wire.Judgment):
                raise TypeError(f"verify returned {type(j).__name__}, not a Judgment")
            return j
        except BaseException as e:  # noqa: BLE001
            raise _failed(e) from None
        finally:
            if _stdout.pending or _stderr.pending:
                log.flush()

    def update(self, sync, event, observation):
        try:
            held = self.held
            if sync.memory is not None or sync.names is not None or sync.instruction is not None:
                held.take(sync)
            obs = held.observation(observation)
            memory = held.the_memory()
            memory._written = 0
            # On an error the host sends the memory again with the next call.
            self.program.update(memory, event, obs)
            return memory.patch()
        except BaseException as e:  # noqa: BLE001
            raise _failed(e) from None
        finally:
            if _stdout.pending or _stderr.pending:
                log.flush()

    def reward(self, key, params, trajectory):
        try:
            return self.program.reward(key, params, trajectory)
        except BaseException as e:  # noqa: BLE001
            raise _failed(e) from None
        finally:
            if _stdout.pending or _stderr.pending:
                log.flush()


_registered = []


def export(cls):
    """Class decorator: this class is the component's program (one per program)."""
    if _registered:
        raise RuntimeError(
            f"two programs exported: {_registered[0].__name__} and {cls.__name__} "
            "(decorate one class with @hymes_sdk.export)"
        )
    _registered.append(cls)
    return cls


_exports = None
_live = False


def exports():
    """The one `Exports` of this instance, made on first use (at build time, by the entry
    module, so a program whose class cannot be made fails its build)."""
    global _exports
    if _exports is None:
        if not _registered:
            raise RuntimeError("the program exported no class: decorate it with @hymes_sdk.export")
        _exports = Exports(_registered[0]())
    return _exports


def first_call():
    """At an instance's first call: seal the sandbox (`sandbox.seal`) and route output to the
    host's log. Not at build time: componentize-py imports modules of its own after the
    program's, and the host's log is a trapping stub there."""
    global _live
    if not _live:
        _live = True
        sandbox.seal()
        log.route()


def _serving():
    if not _live:
        first_call()
    ex = exports()
    # From now on componentize-py's calls reach the program's `Exports` directly (a Python call
    # costs some 3,000 instructions in the sandbox, and every control step makes three).
    for name in ("init", "select", "verify", "update"):
        setattr(ProgramExport, name, staticmethod(getattr(ex, name)))
    RewardExport.reward = staticmethod(ex.reward)
    return ex


def wrap_raw(cls):
    """A program written on the bindings alone (its own `Program` class): the same sandbox
    sealing and log routing at its first call."""

    def wrapped(name):
        inner = getattr(cls, name)

        def method(self, *args):
            if not _live:
                first_call()
            try:
                return inner(self, *args)
            finally:
                log.flush()

        method.__name__ = name
        return method

    names = [n for n in ("init", "select", "verify", "update", "reward") if hasattr(cls, n)]
    return type(cls.__name__, (cls,), {n: wrapped(n) for n in names})


class ProgramExport:
    """componentize-py's `Program` export class."""

    def init(self, instruction, names, observation):
        return _serving().init(instruction, names, observation)

    def select(self, sync, observation):
        return _serving().select(sync, observation)

    def verify(self, sync, evidence):
        return _serving().verify(sync, evidence)

    def update(self, sync, event, observation):
        return _serving().update(sync, event, observation)


class RewardExport:
    """componentize-py's `Reward` export class."""

    def reward(self, key, params, trajectory):
        return _serving().reward(key, params, trajectory)
