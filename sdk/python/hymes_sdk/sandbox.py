"""What a Python program cannot do in the sandbox, said as Python errors instead of traps.

A program built with `--stub-wasi` has no files, sockets, clocks or environment: each WASI call
traps. The SDK turns the common ones into exceptions that name the reason (so the call's error
says "hymes programs have no files" instead of a bare trap), and makes tracebacks work:

- `open()` (builtins, io) and the `time` module's clocks and `sleep` raise `PermissionError`;
- importing a module that was not imported when the program was built (a module CPython would
  read from disk now) raises `ImportError` naming it; a module that is a sandbox escape (`socket`,
  `ssl`, `subprocess`, ...) is refused even at build time;
- `print`, `sys.stderr` and `logging` write to the host's log from the first call on (at build
  time the host's log is a trapping stub, and a build error must still be shown);
- `linecache` serves the source lines it read at build time and never touches the disk, so
  `traceback.format_exc()` shows each frame's line, and tracebacks carry no `^^^` markers (placing
  them compiles source fragments, and a fragment that does not parse traps: `plain_tracebacks`).

What still traps (the host reports it and serves the next call from a fresh instance): a
`compile()`, `exec()` or `eval()` of text that is not valid Python (CPython opens a file to quote
the bad line, and the sandbox has no files), and any other call into WASI the SDK does not cover.

`cache_sources()` runs at build time, after the program's module was imported (componentize-py
pre-initialises the interpreter then, with the program's files readable); `seal()` at an
instance's first call.
"""

import builtins
import io
import linecache
import random  # noqa: F401 (componentize-py imports it after the program: keep it loaded)
import sys
import time

#: Modules refused outright: they reach the network, other processes or the host.
FORBIDDEN = frozenset(
    {
        "socket",
        "_socket",
        "ssl",
        "_ssl",
        "subprocess",
        "_posixsubprocess",
        "urllib.request",
        "http.client",
        "ctypes",
        "multiprocessing",
    }
)


class SandboxError(PermissionError):
    """Something a hymes program may not do."""


def _no_files(*args, **kwargs):
    raise SandboxError("hymes programs have no files (open() is not available in the sandbox)")


def _no_clock(*args, **kwargs):
    raise SandboxError(
        "hymes programs have no clock: use observation.time_s (seconds since the episode start)"
    )


class _Refuse:
    """A meta-path finder in front of every other."""

    def __init__(self, sealed):
        self.sealed = sealed

    def find_spec(self, name, path=None, target=None):
        if name in FORBIDDEN or name.split(".")[0] in FORBIDDEN:
            raise ImportError(
                f"module {name!r} is not available to hymes programs (no sockets or processes in "
                "the sandbox)",
                name=name,
            )
        if self.sealed:
            raise ImportError(
                f"module {name!r} was not imported when the program was built: import it at the "
                "top of the program's module",
                name=name,
            )
        return None


_refuse = _Refuse(sealed=False)


def guard():
    """Refuse the forbidden modules from now on (done when hymes_sdk is imported, and again at
    the first call: componentize-py puts finders of its own in front while it builds)."""
    while _refuse in sys.meta_path:
        sys.meta_path.remove(_refuse)
    sys.meta_path.insert(0, _refuse)


def cache_sources():
    """Read every imported module's source into linecache (at build time)."""
    for module in list(sys.modules.values()):
        f = getattr(module, "__file__", None)
        if isinstance(f, str) and f.endswith(".py"):
            try:
                linecache.getlines(f)
            except Exception:  # noqa: BLE001 (a source we cannot read has no lines shown)
                pass


def _getlines(filename, module_globals=None):
    entry = linecache.cache.get(filename)
    if entry is not None and len(entry) == 4:
        return entry[2]
    return []


def _getline(filename, lineno, module_globals=None):
    lines = _getlines(filename)
    if 1 <= lineno <= len(lines):
        return lines[lineno - 1]
    return ""


def _no_update(filename, module_globals=None):
    return []


def _no_check(filename=None):
    return None


def _no_carets(*args, **kwargs):
    return False


def _no_anchors(segment):
    return None


def plain_tracebacks():
    """Tracebacks without the `^^^` markers under the failing expression. CPython decides where
    they go by parsing the frame's source lines with `ast.parse`; a part of a statement does not
    parse, and a `SyntaxError` raised while compiling makes CPython open the source file to quote
    it: in the sandbox that reaches WASI's stubbed preopens and traps, so an exception raised from
    a multi-line statement (the SDK's own `SandboxError`s among them) became a trap instead of its
    traceback. Each frame still shows its source line."""
    import traceback

    if hasattr(traceback, "_extract_caret_anchors_from_line_segment"):
        traceback._extract_caret_anchors_from_line_segment = _no_anchors
    if hasattr(traceback.StackSummary, "_should_show_carets"):
        traceback.StackSummary._should_show_carets = _no_carets


def seal():
    """Close the sandbox's doors (at an instance's first call)."""
    plain_tracebacks()
    linecache.getlines = _getlines
    linecache.getline = _getline
    linecache.updatecache = _no_update
    linecache.checkcache = _no_check
    linecache.lazycache = lambda *a, **k: False
    builtins.open = _no_files
    io.open = _no_files
    for name in (
        "time",
        "time_ns",
        "monotonic",
        "monotonic_ns",
        "perf_counter",
        "perf_counter_ns",
        "process_time",
        "process_time_ns",
        "thread_time",
        "thread_time_ns",
        "sleep",
        "localtime",
        "gmtime",
        "ctime",
        "asctime",
        "strftime",
    ):
        if hasattr(time, name):
            setattr(time, name, _no_clock)
    _refuse.sealed = True
    guard()
