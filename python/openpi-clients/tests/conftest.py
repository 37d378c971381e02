"""Options and shared helpers for the openpi-client suite against a running `hymes serve`.

    python -m pytest python/openpi-clients/tests --server ws://127.0.0.1:8000 \
        [--api-key KEY] [--max-sessions 64] [--episode-requests N] [--idle-timeout-s S]

The server is started by the caller (the suite never starts one): `--server` is required, and a run
without it stops with a usage error instead of skipping. `--api-key`, `--max-sessions` and
`--episode-requests`, `--idle-timeout-s` say how that server was started, so the tests of those features know what to
expect; a test whose feature the server was not started with is skipped with the reason printed.
"""

from __future__ import annotations

import signal
import urllib.parse

import pytest

# Every test gets this long before it fails (a server that never answers must not hang the suite;
# openpi's client has no timeout of its own).
TEST_TIMEOUT_S = 120


def pytest_addoption(parser):
    group = parser.getgroup("hymes", "hymes serve under test")
    group.addoption("--server", default=None, help="ws://HOST:PORT of a running `hymes serve` (required)")
    group.addoption("--api-key", default=None, help="the key the server was started with (--api-key-env)")
    group.addoption("--max-sessions", type=int, default=64, help="the server's --max-sessions (default 64)")
    group.addoption(
        "--episode-requests", type=int, default=None, help="the server's --episode-requests, when it was given"
    )
    group.addoption(
        "--idle-timeout-s", type=float, default=None, help="the server's --idle-timeout-s, when it is short enough to wait for"
    )


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than a few seconds")
    if config.option.help or config.option.collectonly:
        return
    server = config.getoption("--server")
    if not server:
        raise pytest.UsageError(
            "the openpi-client suite needs a running `hymes serve`: pass --server ws://HOST:PORT "
            "(start one with `hymes serve --policy DIR --program P.wasm --port 0` and use the URL it prints)"
        )
    url = urllib.parse.urlsplit(server)
    if url.scheme != "ws" or not url.hostname or not url.port:
        raise pytest.UsageError(f"--server must look like ws://HOST:PORT, got {server!r}")


class Server:
    """Where the server under test listens, and how it was started."""

    def __init__(self, config):
        url = urllib.parse.urlsplit(config.getoption("--server"))
        self.url = f"ws://{url.hostname}:{url.port}"
        self.host = url.hostname
        self.port = url.port
        self.api_key = config.getoption("--api-key")
        self.max_sessions = config.getoption("--max-sessions")
        self.episode_requests = config.getoption("--episode-requests")
        self.idle_timeout_s = config.getoption("--idle-timeout-s")

    @property
    def headers(self):
        return {"Authorization": f"Api-Key {self.api_key}"} if self.api_key else None


@pytest.fixture(scope="session")
def server(request):
    return Server(request.config)


@pytest.fixture(autouse=True)
def _timeout():
    """Fails a test that runs past TEST_TIMEOUT_S (SIGALRM interrupts a blocked recv)."""

    def expired(signum, frame):
        pytest.fail(f"test ran past {TEST_TIMEOUT_S} s: the server stopped answering?", pytrace=False)

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(TEST_TIMEOUT_S)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)
