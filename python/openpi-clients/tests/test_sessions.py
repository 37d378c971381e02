"""Sessions: each connection its own program memory (the test program's `requests` counter), the
bound on sessions, and episodes ended by --episode-requests."""

import concurrent.futures
import threading
import time

import pytest
import websockets
from openpi_client import msgpack_numpy

from clients import (
    RECV_TIMEOUT_S,
    check_actions,
    close,
    healthy,
    libero_observation,
    metadata,
    policy,
    raw,
    robomemarena_observation,
    session,
)

SESSIONS = 64
REQUESTS = 3


def test_concurrent_sessions_each_keep_their_own_memory(server):
    """64 openpi clients at once (one thread each), 3 requests each: every reply's
    `hymes.counters.requests` is that session's own request number, and the session ids differ."""
    sessions = min(SESSIONS, server.max_sessions)
    barrier = threading.Barrier(sessions, timeout=60)

    def run(i):
        client = policy(server)
        try:
            meta = client.get_server_metadata()
            barrier.wait()  # every session is open before any sends: all 64 are concurrent
            seen = []
            for n in range(1, REQUESTS + 1):
                obs = libero_observation() if i % 2 else robomemarena_observation()
                reply = client.infer(obs)
                check_actions(reply, meta)
                info = reply["hymes"]
                seen.append((n, info["request"], info["counters"].get("requests"), info["session"]))
                barrier.wait()  # lock-step, so requests of different sessions interleave
            return meta["session"], seen
        finally:
            close(client)

    with concurrent.futures.ThreadPoolExecutor(max_workers=sessions) as pool:
        results = list(pool.map(run, range(sessions)))

    ids = [sid for sid, _ in results]
    assert len(set(ids)) == sessions, f"session ids repeat: {sorted(ids)}"
    for sid, seen in results:
        for n, request, counter, reply_sid in seen:
            assert reply_sid == sid, f"session {sid}: reply {n} says session {reply_sid}"
            assert request == n, f"session {sid}: reply {n} says request {request}"
            assert counter == n, (
                f"session {sid}: reply {n} has counters.requests {counter}: "
                "sessions share (or lose) program memory"
            )
    healthy(server)


def test_past_max_sessions_is_refused_and_others_served(server):
    """With --max-sessions open, one more connection gets "hymes: too many sessions ..." and is
    closed; the open ones keep being served, and after one closes a new one is admitted."""
    clients = []
    try:
        for _ in range(server.max_sessions):
            clients.append(policy(server))
        with raw(server) as extra:
            frame = extra.recv(timeout=RECV_TIMEOUT_S)
            assert isinstance(frame, str), (
                f"session {server.max_sessions + 1} of --max-sessions {server.max_sessions} was admitted "
                "(got binary metadata); was the server started with another --max-sessions? (pass it)"
            )
            assert frame.startswith("hymes: too many sessions"), frame
            print(frame)
            with pytest.raises(websockets.ConnectionClosed):
                extra.recv(timeout=RECV_TIMEOUT_S)
        check_actions(clients[0].infer(libero_observation()), clients[0].get_server_metadata())
        close(clients.pop())
    finally:
        for client in clients:
            close(client)
    healthy(server)


def test_episode_requests_ends_episode_and_new_prompt_starts_fresh(server):
    """After N requests in an episode the server answers "hymes: episode ended ..." (openpi's
    client raises it; LIBERO's main.py catches it and goes on to its next episode on the same
    connection); a new prompt then starts a new episode with fresh program memory."""
    n = server.episode_requests
    if not n:
        pytest.skip("the server was not started with --episode-requests (pass --episode-requests N to test it)")
    client = policy(server)
    try:
        meta = client.get_server_metadata()
        first = None
        for k in range(1, n + 1):
            info = client.infer(libero_observation("task one"))["hymes"]
            first = first if first is not None else info["episode"]
            assert info["episode"] == first and info["counters"].get("requests") == k, info
        with pytest.raises(RuntimeError) as ended:
            client.infer(libero_observation("task one"))
        text = str(ended.value).split("\n", 1)[-1]
        assert text.startswith("hymes: episode ended"), text
        print(text)
        reply = client.infer(libero_observation("task two"))
        check_actions(reply, meta)
        info = reply["hymes"]
        assert info["episode"] != first, f"a new prompt after the end should start a new episode: {info}"
        assert info["counters"].get("requests") == 1, f"a new episode should start with fresh memory: {info}"
        assert info["session"] == meta["session"], info
    finally:
        close(client)


def test_episode_end_then_same_prompt_starts_next_episode(server):
    """openpi's LIBERO main.py with --args.num-trials-per-task > 1 (50 by default) sends the same
    prompt again after an episode ends (it never calls reset(), which sends nothing anyway): the
    request after "hymes: episode ended" must start the next episode, not end again."""
    n = server.episode_requests
    if not n:
        pytest.skip("the server was not started with --episode-requests (pass --episode-requests N to test it)")
    client = policy(server)
    try:
        meta = client.get_server_metadata()
        episodes = []
        for trial in range(2):
            for k in range(1, n + 1):
                reply = client.infer(libero_observation("the same task"))
                check_actions(reply, meta)
                info = reply["hymes"]
                assert info["counters"].get("requests") == k, f"trial {trial + 1}, request {k}: {info}"
                episodes.append(info["episode"])
            with pytest.raises(RuntimeError, match="hymes: episode ended"):
                client.infer(libero_observation("the same task"))
        assert episodes[0] != episodes[-1], f"both trials ran in one episode: {episodes}"
    finally:
        close(client)


def test_idle_session_times_out_and_others_served(server):
    """A session with no request for --idle-timeout-s after its last one gets a "hymes: " text
    frame and is closed; a session that keeps asking is not. (Before its first request a session
    has --first-request-timeout-s instead: openpi's LIBERO client builds its environment then.)"""
    idle_s = server.idle_timeout_s
    if not idle_s:
        pytest.skip("no --idle-timeout-s given (start the server with a short one, e.g. 2, and pass it)")
    if idle_s > 30:
        pytest.skip(f"--idle-timeout-s {idle_s} is too long to wait for in a test")
    with raw(server) as idle, session(server) as busy:
        metadata(idle)
        idle.send(msgpack_numpy.packb(libero_observation("one request, then silence")))
        assert isinstance(idle.recv(timeout=RECV_TIMEOUT_S), bytes), "the first request is served"
        meta = busy.get_server_metadata()
        started = time.monotonic()
        asked = 0
        while time.monotonic() - started < idle_s * 1.5:
            asked += 1  # a prompt of its own each time: no --episode-requests budget runs out
            check_actions(busy.infer(libero_observation(f"keep asking {asked}")), meta)
            time.sleep(idle_s / 4)
        frame = idle.recv(timeout=idle_s + RECV_TIMEOUT_S)
        assert isinstance(frame, str) and frame.startswith("hymes: "), f"want a text frame saying why: {frame!r:.200}"
        assert "idle" in frame.lower(), frame
        print(frame)
        with pytest.raises(websockets.ConnectionClosed):
            idle.recv(timeout=RECV_TIMEOUT_S)
        check_actions(busy.infer(libero_observation("asked after the idle one closed")), meta)
