"""Tiny pi0, pi0.5 and SmolVLA through the protocol, over a real websocket: metadata, the outside
Euler loop against LeRobot's own sample_actions (both time conventions), prefix lifetimes, and the
typed errors after which the connection stays usable."""

import msgpack
import numpy as np
import pytest

from conftest import MAX_BATCH, MAX_PREFIXES, observation
from hymes_vla import protocol as p

KINDS = ["pi0", "pi05", "smolvla"]
TOLERANCE = 1e-5


def make_prefix(client, batch=2, seed=0) -> int:
    reply = client.request(observation(client.metadata, batch, seed))
    assert reply["type"] == "prefix", reply
    assert reply["batch"] == batch and reply["seq"] == client.seq
    return reply["prefix"]


def noise_for(meta, batch, seed=1):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((batch, meta["chunk"], meta["padded_dim"])).astype(np.float32)


def velocity(client, prefix, x, t):
    reply = client.request({"type": "velocity", "prefix": prefix, "x": x, "t": t})
    assert reply["type"] == "velocity", reply
    assert reply["seq"] == client.seq
    v = reply["v"]
    assert v.dtype.str == "<f4" and v.shape == x.shape and np.isfinite(v).all()
    return v


def sample(client, prefix, noise):
    reply = client.request({"type": "sample", "prefix": prefix, "noise": noise})
    assert reply["type"] == "chunk", reply
    return reply["actions"]


def assert_usable(client, prefix=None, batch=1):
    """The connection still answers: a velocity call on a live prefix of that batch."""
    meta = client.metadata
    prefix = prefix if prefix is not None else make_prefix(client, batch=batch)
    x = np.zeros((batch, meta["chunk"], meta["padded_dim"]), np.float32)
    velocity(client, prefix, x, np.ones(batch, np.float32))


@pytest.mark.parametrize("kind", KINDS)
def test_metadata(connect, kind):
    meta = connect(kind).metadata
    assert meta["type"] == "metadata" and meta["protocol"] == "hymes-velocity" and meta["version"] == 1
    assert meta["model"].startswith("lerobot/") and "tiny" in meta["model"] and "fallback" in meta["model"]
    assert (meta["chunk"], meta["action_dim"], meta["padded_dim"], meta["steps"]) == (50, 6, 32, 10)
    assert meta["time"] == "noise-at-one" and meta["action_space"] == "joint-positions"
    norm = meta["normalization"]
    assert norm["mean"].dtype.str == "<f4" and norm["mean"].shape == (6,) and not norm["mean"].any()
    assert norm["std"].dtype.str == "<f4" and (norm["std"] == 1).all()
    assert meta["images"] == [{"name": "observation.images.base", "height": 224, "width": 224}]
    assert meta["state_dim"] == 6 and meta["prompt"] == "text"
    assert (meta["max_batch"], meta["max_prefixes"]) == (MAX_BATCH, MAX_PREFIXES)
    assert connect(kind, "noise-at-zero").metadata["time"] == "noise-at-zero"


@pytest.mark.parametrize("kind", KINDS)
def test_euler_through_velocity_is_lerobots_sample(connect, kind):
    client = connect(kind)
    meta, batch = client.metadata, 2
    prefix = make_prefix(client, batch)
    noise = noise_for(meta, batch)
    n = meta["steps"]
    dt = -1.0 / n
    x = noise.copy()
    for k in range(n):  # LeRobot's euler_integrate: t_k = 1 + k dt, x += dt v
        x = x + np.float32(dt) * velocity(client, prefix, x, np.full(batch, 1.0 + k * dt, np.float32))
    reference = sample(client, prefix, noise)
    assert reference.shape == noise.shape
    assert np.abs(x - reference).max() <= TOLERANCE
    # Not vacuous: the chunk moved away from the noise, and the two episodes differ.
    assert np.abs(reference - noise).max() > 1e-2
    assert np.abs(reference[0] - reference[1]).max() > 1e-4


@pytest.mark.parametrize("kind", KINDS)
def test_euler_under_noise_at_zero_is_the_same_flow(connect, kind):
    paper = connect(kind, "noise-at-zero")
    meta, batch = paper.metadata, 2
    prefix = make_prefix(paper, batch)
    noise = noise_for(meta, batch, seed=2)
    n = meta["steps"]
    x = noise.copy()
    for k in range(n):  # the paper's convention: tau_k = k / N, x += (1/N) v
        x = x + np.float32(1.0 / n) * velocity(paper, prefix, x, np.full(batch, k / n, np.float32))
    assert np.abs(x - sample(paper, prefix, noise)).max() <= TOLERANCE
    # The mapping is v = -u at tau = 1 - t, against the noise-at-one server.
    lerobot = connect(kind)
    other = make_prefix(lerobot, batch)
    u = velocity(lerobot, other, noise, np.full(batch, 0.7, np.float32))
    v = velocity(paper, prefix, noise, np.full(batch, 0.3, np.float32))
    assert np.abs(v + u).max() <= TOLERANCE


@pytest.mark.parametrize("kind", ["pi0", "smolvla"])
def test_tokens_stand_in_for_the_prompt(connect, kind):
    client = connect(kind)
    meta = client.metadata
    by_text = make_prefix(client, batch=1)
    request = observation(meta, 1)
    prompt = request.pop("prompt")[0] + "\n"  # pi0's and SmolVLA's processors add the newline
    data = np.frombuffer(prompt.encode(), np.uint8).astype(np.int64) + 1000  # the fallback tokenizer
    tokens = np.zeros((1, 48), np.int64)
    tokens[0, : data.size] = data
    mask = tokens != 0
    reply = client.request({**request, "tokens": tokens, "token_mask": mask})
    assert reply["type"] == "prefix", reply
    x = noise_for(meta, 1)
    t = np.full(1, 0.5, np.float32)
    assert np.abs(velocity(client, by_text, x, t) - velocity(client, reply["prefix"], x, t)).max() == 0
    bad = client.request({**request, "tokens": tokens + 10**9, "token_mask": mask})
    assert bad["type"] == "error" and bad["code"] == "bad-request"


@pytest.mark.parametrize("kind", KINDS)
def test_release_and_eviction(connect, kind):
    client = connect(kind)
    meta = client.metadata
    x = noise_for(meta, 1)
    t = np.ones(1, np.float32)
    first = make_prefix(client, batch=1)
    reply = client.request({"type": "release", "prefix": first})
    assert reply == {"type": "released", "seq": client.seq}
    gone = client.request({"type": "velocity", "prefix": first, "x": x, "t": t})
    assert gone["type"] == "error" and gone["code"] == "unknown-prefix" and gone["seq"] == client.seq
    assert client.request({"type": "release", "prefix": 12345})["type"] == "released"
    held = [make_prefix(client, batch=1, seed=s) for s in range(MAX_PREFIXES + 1)]
    evicted = client.request({"type": "sample", "prefix": held[0], "noise": x})
    assert evicted["type"] == "error" and evicted["code"] == "unknown-prefix"
    for prefix in held[1:]:
        velocity(client, prefix, x, t)
    # Prefixes belong to their connection.
    stranger = connect(kind).request({"type": "velocity", "prefix": held[-1], "x": x, "t": t})
    assert stranger["code"] == "unknown-prefix"


def ndarray_map(dtype: str, shape, data: bytes) -> dict:
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": list(shape)}


@pytest.mark.parametrize("kind", KINDS)
def test_typed_errors_leave_the_connection_usable(connect, kind):
    client = connect(kind)
    meta = client.metadata
    prefix = make_prefix(client, batch=2)
    chunk, padded = meta["chunk"], meta["padded_dim"]
    x = np.zeros((2, chunk, padded), np.float32)
    t = np.ones(2, np.float32)

    def expect(reply, code, seq, *words):
        assert reply["type"] == "error" and reply["code"] == code, reply
        assert reply["seq"] == seq and isinstance(reply["message"], str)
        for word in words:
            assert word in reply["message"], reply["message"]
        assert_usable(client, prefix, batch=2)

    # A malformed frame, a frame that is not a map, a text frame: no seq to be read.
    expect(client.send_raw(b"\xc1\x00"), "bad-request", None)
    expect(client.send_raw(msgpack.packb([1, 2, 3])), "bad-request", None)
    expect(client.send_raw("hello"), "bad-request", None)
    # An unknown or missing type; a missing seq.
    expect(client.request({"type": "teleport"}, seq=41), "bad-request", 41, "teleport")
    expect(client.request({"prefix": prefix}, seq=42), "bad-request", 42)
    expect(client.send_raw(p.pack({"type": "velocity", "prefix": prefix, "x": x, "t": t})), "bad-request", None, "seq")
    # Wrong shapes name the key, what was expected and what came.
    wrong = np.zeros((2, chunk, padded - 1), np.float32)
    expect(client.request({"type": "velocity", "prefix": prefix, "x": wrong, "t": t}, seq=43),
           "shape", 43, "`x`", f"[2, {chunk}, {padded}]", f"[2, {chunk}, {padded - 1}]")
    expect(client.request({"type": "velocity", "prefix": prefix, "x": x, "t": np.ones(3, np.float32)}, seq=44),
           "shape", 44, "`t`")
    request = observation(meta, 2)
    request["images"][meta["images"][0]["name"]] = np.zeros((2, 100, 100, 3), np.uint8)
    expect(client.request(request, seq=45), "shape", 45, meta["images"][0]["name"])
    # Refused dtypes (complex, object) and a wrong but allowed one.
    for dtype, size in (("<c8", 8), ("|O", 8)):
        frame = msgpack.packb({"type": "velocity", "seq": 46, "prefix": prefix,
                               "x": ndarray_map(dtype, [2, chunk, padded], b"\0" * (2 * chunk * padded * size)),
                               "t": ndarray_map("<f4", [2], b"\0" * 8)}, use_bin_type=True)
        expect(client.send_raw(frame), "bad-request", 46, dtype)
    expect(client.request({"type": "velocity", "prefix": prefix, "x": x.astype(np.int64), "t": t}, seq=47),
           "bad-request", 47, "<f4")
    # A batch over max_batch; a velocity batch that is not the prefix's.
    expect(client.request(observation(meta, MAX_BATCH + 1), seq=48), "too-large", 48, "max_batch")
    expect(client.request({"type": "velocity", "prefix": prefix, "x": x[:1], "t": t[:1]}, seq=49), "shape", 49)
    # Missing keys.
    expect(client.request({"type": "velocity", "prefix": prefix, "t": t}, seq=50), "bad-request", 50, "`x`")
    request = observation(meta, 2)
    del request["prompt"]
    expect(client.request(request, seq=51), "bad-request", 51, "prompt")


def test_a_frame_over_the_limit_is_too_large(connect):
    client = connect("smolvla")
    big = np.zeros(p.MAX_FRAME // 4 + 16, np.float32)
    reply = client.request({"type": "velocity", "prefix": 1, "x": big, "t": np.ones(1, np.float32)}, seq=7)
    assert reply["type"] == "error" and reply["code"] == "too-large" and reply["seq"] is None
    assert_usable(client)


@pytest.mark.parametrize("kind", ["pi0", "smolvla"])
def test_concurrent_connections_integrate_independently(connect, kind):
    """Two clients integrating at once (SmolVLA appends to and crops each prefix's cache; the
    server's lock keeps the calls apart): each still gets exactly LeRobot's chunk."""
    import threading

    clients = [connect(kind) for _ in range(2)]
    results, errors = {}, []

    def run(index):
        try:
            client = clients[index]
            meta = client.metadata
            prefix = make_prefix(client, batch=1, seed=10 + index)
            noise = noise_for(meta, 1, seed=20 + index)
            x, dt = noise.copy(), -1.0 / meta["steps"]
            for k in range(meta["steps"]):
                x = x + np.float32(dt) * velocity(client, prefix, x, np.full(1, 1.0 + k * dt, np.float32))
            results[index] = (x, sample(client, prefix, noise))
        except Exception as error:  # surfaced below
            errors.append(error)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert not errors, errors
    for x, reference in results.values():
        assert np.abs(x - reference).max() <= TOLERANCE
    assert np.abs(results[0][1] - results[1][1]).max() > 1e-4
