"""Logging through the host's `log` import, the one capability a program has.

`print` (stdout at info, stderr at warn) and the `logging` module are routed here too: under
`--stub-wasi` a component has no stdout, and a plain `print` would trap.
"""

import logging
import sys

from ._wire import Level, host

_log = host.log


def debug(message):
    _log(Level.DEBUG, str(message))


def info(message):
    _log(Level.INFO, str(message))


def warn(message):
    _log(Level.WARN, str(message))


def error(message):
    _log(Level.ERROR, str(message))


class HostStream:
    """A text stream whose every line becomes one `host.log` line at `level`."""

    def __init__(self, level):
        self.level = level
        self.pending = ""

    def write(self, text):
        text = str(text)
        if "\n" not in text:
            self.pending += text
            return len(text)
        lines = (self.pending + text).split("\n")
        self.pending = lines.pop()
        for line in lines:
            _log(self.level, line)
        return len(text)

    def flush(self):
        if self.pending:
            _log(self.level, self.pending)
            self.pending = ""

    def isatty(self):
        return False

    def writable(self):
        return True


class HostHandler(logging.Handler):
    """A `logging` handler that writes each record as one host log line."""

    def emit(self, record):
        try:
            message = self.format(record)
        except Exception:  # a bad format string must not fail the call
            message = str(record.msg)
        if record.levelno >= logging.ERROR:
            level = Level.ERROR
        elif record.levelno >= logging.WARNING:
            level = Level.WARN
        elif record.levelno >= logging.INFO:
            level = Level.INFO
        else:
            level = Level.DEBUG
        _log(level, message)


stdout = HostStream(Level.INFO)
stderr = HostStream(Level.WARN)


class _NoClock:
    """What `logging` reads the time from: a program has no clock, so a record's `created` is 0
    (the host stamps its log lines itself)."""

    @staticmethod
    def time():
        return 0.0

    @staticmethod
    def time_ns():
        return 0


def route():
    """Send `print`, `sys.stderr` and `logging` to the host's log (at an instance's first call)."""
    sys.stdout = stdout
    sys.stderr = stderr
    # A log record asks for the time, the process and the thread: a sandboxed program has
    # none of them (each is a trapping WASI call).
    logging.time = _NoClock
    logging.logThreads = False
    logging.logProcesses = False
    logging.logMultiprocessing = False
    root = logging.getLogger()
    root.handlers[:] = [HostHandler()]
    root.setLevel(logging.INFO)


def flush():
    """Write out a partial line left in stdout or stderr (at the end of each call)."""
    stdout.flush()
    stderr.flush()
