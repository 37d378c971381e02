"""openpi's PyPI client (openpi-client 0.1.2) against `hymes serve`: the metadata frame, and action
chunks back for the observations LIBERO's and RoboMemArena's clients send."""

import numbers
import urllib.request

import numpy as np
import pytest

from clients import check_actions, close, libero_observation, policy, robomemarena_observation, session


def test_metadata_on_connect(server):
    with session(server) as client:
        meta = client.get_server_metadata()
    assert isinstance(meta, dict), meta
    missing = {"server", "policy", "program", "action_space", "action_dim", "chunk", "session"} - set(meta)
    assert not missing, f"metadata lacks {sorted(missing)}: {meta}"
    assert meta["server"] == "hymes", meta
    policy = meta["policy"]
    if isinstance(policy, dict):  # {name, digest}, like the program
        assert isinstance(policy.get("name"), str) and policy["name"], f"policy should name itself: {policy}"
    else:
        assert isinstance(policy, str) and policy, f"policy should be a name or {{name, digest}}: {policy!r}"
    program = meta["program"]
    assert isinstance(program, dict) and {"name", "digest"} <= set(program), f"program should be {{name, digest}}: {program}"
    assert isinstance(program["name"], str) and program["name"], program
    assert isinstance(program["digest"], str) and program["digest"], program
    assert meta["action_space"] in ("ee-delta", "joint-positions"), meta
    assert isinstance(meta["action_dim"], int) and meta["action_dim"] > 0, meta
    if meta["action_space"] == "ee-delta":
        assert meta["action_dim"] == 7, f"EE-delta actions are 7-D (xyz, rotation, gripper): {meta}"
    assert isinstance(meta["chunk"], int) and meta["chunk"] >= 1, meta
    assert isinstance(meta["session"], int), meta


def test_metadata_session_ids_differ(server):
    with session(server) as a, session(server) as b:
        assert a.get_server_metadata()["session"] != b.get_server_metadata()["session"]


def test_libero_observation_gets_actions(server):
    with session(server) as client:
        meta = client.get_server_metadata()
        reply = client.infer(libero_observation())
    actions = check_actions(reply, meta)
    if meta["action_space"] == "ee-delta":
        # openpi's LIBERO client executes the first replan_steps (5) rows of each chunk and asserts
        # there are at least that many; it calls .tolist() on each row.
        assert meta["chunk"] >= 5, f"LIBERO's client needs chunks of at least 5 rows: {meta}"
        assert all(len(row.tolist()) == 7 for row in actions[:5])


def test_reply_carries_timing_and_session_state(server):
    with session(server) as client:
        meta = client.get_server_metadata()
        reply = client.infer(libero_observation())
    timing = reply.get("server_timing")
    assert isinstance(timing, dict) and isinstance(timing.get("infer_ms"), numbers.Real), reply.keys()
    assert timing["infer_ms"] >= 0, timing
    info = reply.get("hymes")
    assert isinstance(info, dict), f"the reply should carry `hymes`: keys {sorted(reply)}"
    missing = {"session", "request", "episode", "stage", "stage_name", "counters"} - set(info)
    assert not missing, f"`hymes` lacks {sorted(missing)}: {info}"
    assert info["session"] == meta["session"], (info, meta)
    assert info["request"] == 1, info
    assert isinstance(info["counters"], dict), info
    for name, value in info["counters"].items():
        assert isinstance(name, str) and isinstance(value, numbers.Real), info["counters"]


def test_robomemarena_observation_gets_actions(server):
    obs = robomemarena_observation()
    with session(server) as client:
        meta = client.get_server_metadata()
        replies = [client.infer(obs) for _ in range(2)]
    for reply in replies:
        check_actions(reply, meta)


def test_libero_state_float32_also_served(server):
    obs = libero_observation()
    obs["observation/state"] = obs["observation/state"].astype(np.float32)
    with session(server) as client:
        check_actions(client.infer(obs), client.get_server_metadata())


def test_many_requests_on_one_session(server):
    with session(server) as client:
        meta = client.get_server_metadata()
        limit = server.episode_requests or 20
        for n in range(1, min(limit, 20) + 1):
            reply = client.infer(libero_observation())
            check_actions(reply, meta)
            assert reply["hymes"]["request"] == n, reply["hymes"]


def test_healthz(server):
    with urllib.request.urlopen(f"http://{server.host}:{server.port}/healthz", timeout=10) as response:
        assert response.status == 200


def test_api_key(server):
    """With --api-key-env, a client without the key (or with a wrong one) gets no metadata and no
    actions: the handshake is refused, or the first frame is a refusal, or the connection closes."""
    if not server.api_key:
        pytest.skip("the server was not started with an api key (pass --api-key KEY to test it)")
    for key in (None, "not-" + server.api_key):
        with pytest.raises(Exception) as refused:
            client = policy(server, api_key=key)
            close(client)
        print(f"api key {key!r}: refused with {type(refused.value).__name__}: {refused.value}")
    with session(server, api_key=server.api_key) as client:
        check_actions(client.infer(libero_observation()), client.get_server_metadata())
