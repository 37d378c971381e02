"""Malformed frames: each gets one text frame starting "hymes: " that names what is wrong (openpi's
client raises it as RuntimeError), then the server closes that connection, and a healthy session
opened afterwards is still served.

Cases openpi's client can express go through its own `infer` (it packs whatever it is given); the
rest (bytes that are not msgpack, a hand-made ndarray map) go as raw frames over websockets.
"""

import msgpack
import numpy as np
import pytest
import websockets
from openpi_client import msgpack_numpy

from clients import RECV_TIMEOUT_S, check_actions, healthy, libero_observation, metadata, raw, session

CLOSE_TIMEOUT_S = 10  # how long the server may take to close a connection it refused
ERROR_PREFIX = "Error in inference server:\n"  # what openpi's client puts before the server's text


def without(key):
    obs = libero_observation()
    del obs[key]
    return obs


def with_state(state):
    obs = libero_observation()
    obs["observation/state"] = state
    return obs


def str_keyed_state():
    """An ndarray map as a careless encoder writes it: str keys where openpi's encoding has bin."""
    obs = libero_observation()
    state = np.zeros(8, np.float64)
    packed = msgpack_numpy.packb({k: v for k, v in obs.items() if k != "observation/state"})
    body = msgpack.unpackb(packed, raw=False, strict_map_key=False)
    body["observation/state"] = {"__ndarray__": True, "data": state.tobytes(), "dtype": "<f8", "shape": [8]}
    return msgpack.packb(body, use_bin_type=True)


def oversized():
    """A well-formed LIBERO observation carrying 100 MB more: over any sane frame limit."""
    obs = libero_observation()
    obs["padding"] = np.zeros(100 * 1024 * 1024, np.uint8)
    return obs


# name -> (what to send: an observation for openpi's client, or raw bytes; words one of which the
# error text must contain)
CASES = {
    "not-msgpack": (lambda: b"\xc1\xc1\xc1 this is not msgpack", ["msgpack"]),
    "not-a-map": (lambda: msgpack_numpy.packb([1, 2, 3]), ["map"]),
    "state-int64": (lambda: with_state(np.arange(8, dtype=np.int64)), ["observation/state"]),
    "state-strings": (lambda: with_state([str(i) for i in range(8)]), ["observation/state"]),
    "state-shape-7": (lambda: with_state(np.zeros(7, np.float64)), ["observation/state"]),
    "missing-state": (lambda: without("observation/state"), ["observation/state"]),
    "missing-prompt": (lambda: without("prompt"), ["prompt"]),
    "ndarray-str-keys": (str_keyed_state, ["observation/state"]),
    "100-MB-frame": (oversized, ["size", "large", "limit", "bytes", "MB", "MiB"]),
}


def assert_names(text, words):
    assert text.startswith("hymes: "), f"the error text should start with 'hymes: ', got {text[:300]!r}"
    assert any(w.lower() in text.lower() for w in words), f"the error should name one of {words}: {text[:300]!r}"


def assert_closed(conn):
    """After the error the server closes that connection: nothing more comes but the close."""
    with pytest.raises(websockets.ConnectionClosed):
        extra = conn.recv(timeout=CLOSE_TIMEOUT_S)
        pytest.fail(f"after the error frame the server sent another frame: {extra!r:.200}")


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_frame_gets_text_error_and_server_goes_on(server, case):
    build, words = CASES[case]
    payload = build()
    if isinstance(payload, bytes):
        with raw(server) as conn:
            metadata(conn)
            conn.send(payload)
            reply = conn.recv(timeout=RECV_TIMEOUT_S)
            assert isinstance(reply, str), f"{case}: want a text frame, got a binary one: {reply[:200]!r}"
            assert_names(reply, words)
            print(f"{case}: {reply}")
            assert_closed(conn)
    else:
        with session(server) as client:
            try:
                reply = client.infer(payload)
            except RuntimeError as e:
                text = str(e)
                assert text.startswith(ERROR_PREFIX), text
                text = text[len(ERROR_PREFIX) :]
            except websockets.ConnectionClosed as e:
                pytest.fail(f"{case}: the server closed the connection ({e}) without a text frame saying why")
            else:
                pytest.fail(f"{case}: served instead of refused: keys {sorted(reply)}")
            assert_names(text, words)
            print(f"{case}: {text}")
            assert_closed(client._ws)
    healthy(server)


def test_text_frame_instead_of_binary(server):
    """An observation must be a binary frame; a text frame is refused the same way."""
    with raw(server) as conn:
        metadata(conn)
        conn.send('{"observation/state": [0, 0, 0, 0, 0, 0, 0, 0], "prompt": "json"}')
        reply = conn.recv(timeout=RECV_TIMEOUT_S)
        assert isinstance(reply, str), f"want a text frame, got a binary one: {reply[:200]!r}"
        assert_names(reply, ["text", "binary", "msgpack"])
        assert_closed(conn)
    healthy(server)


def test_client_vanishing_does_not_hurt_others(server):
    """A client may drop its TCP connection without a close frame, even mid-request."""
    with raw(server) as idle:
        metadata(idle)
        idle.socket.close()
    with raw(server) as busy:
        metadata(busy)
        busy.send(msgpack_numpy.packb(libero_observation()))
        busy.socket.close()
    healthy(server)


def test_error_in_one_session_leaves_a_concurrent_one_alone(server):
    """A session open before another's malformed frame keeps being served on its connection."""
    with session(server) as steady:
        meta = steady.get_server_metadata()
        check_actions(steady.infer(libero_observation()), meta)
        with raw(server) as bad:
            metadata(bad)
            bad.send(b"\xc1")
            assert isinstance(bad.recv(timeout=RECV_TIMEOUT_S), str)
        reply = steady.infer(libero_observation())
        check_actions(reply, meta)
        assert reply["hymes"]["request"] == 2, reply["hymes"]
