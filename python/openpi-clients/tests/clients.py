"""The observations real clients send, and small helpers around openpi's own client.

LIBERO's shape is what openpi's `examples/libero/main.py` builds per request; RoboMemArena's adds
the pi0-style camera keys, float32 state and, in its memory mode, nested maps, bool arrays and
history arrays (../shared/facts/openpi-protocol.md, robomemarena.md).
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import websockets.sync.client
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy

RECV_TIMEOUT_S = 30
IMAGE = (224, 224, 3)


def image(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, IMAGE, dtype=np.uint8)


def libero_observation(prompt: str = "pick up the black bowl and place it on the plate", z: float = 1.18) -> dict:
    """One request of openpi's LIBERO client: two uint8 cameras, float64 (8,) state, prompt."""
    state = np.array([-0.21, 0.0, z, 3.14, 0.0, 0.0, 0.04, -0.04], dtype=np.float64)
    return {
        "observation/image": image(1),
        "observation/wrist_image": image(2),
        "observation/state": state,
        "prompt": prompt,
    }


def robomemarena_observation(prompt: str = "put the butter and the popcorn in the basket") -> dict:
    """RoboMemArena's memory-mode request: LIBERO's keys with float32 state, pi0 camera keys,
    nested maps of history images and masks, bool arrays, a (4, 8) float32 state history."""
    obs = libero_observation(prompt)
    obs["observation/state"] = obs["observation/state"].astype(np.float32)
    obs["base_0_rgb"] = image(3)
    obs["left_wrist_0_rgb"] = image(4)
    obs["right_wrist_0_rgb"] = np.zeros(IMAGE, np.uint8)
    obs["image_mask"] = {
        "base_0_rgb": np.array(True),
        "left_wrist_0_rgb": np.array(True),
        "right_wrist_0_rgb": np.array(False),
    }
    obs["images_history"] = {"cam_high": np.stack([image(10 + i) for i in range(4)])}
    obs["history_mask"] = np.array([True, True, True, False])
    obs["state_history"] = np.tile(obs["observation/state"], (4, 1)).astype(np.float32)
    return obs


# How long a client waits for a session slot: the server frees a closed session's slot a moment
# after the close handshake, so a test that needs every slot right after another closed its
# sessions may be refused "too many sessions" for a few milliseconds (a slot that stays taken
# longer than this is a leak, and fails).
SLOT_WAIT_S = 5.0


def policy(server, **kwargs) -> WebsocketClientPolicy:
    """openpi's client, made the way openpi's LIBERO client makes it (host, port), with the key.
    openpi's client reads the first frame as msgpack, so a text refusal ("hymes: too many
    sessions") raises TypeError there: that is retried for SLOT_WAIT_S."""
    kwargs.setdefault("api_key", server.api_key)
    deadline = time.monotonic() + SLOT_WAIT_S
    while True:
        try:
            return WebsocketClientPolicy(server.host, server.port, **kwargs)
        except TypeError:
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"the server sent a text frame instead of metadata for {SLOT_WAIT_S} s "
                    "(refused: too many sessions? a closed session's slot not freed?)"
                ) from None
            time.sleep(0.05)


def close(client: WebsocketClientPolicy) -> None:
    """openpi's client has no close(); its connection is `_ws`."""
    with contextlib.suppress(Exception):
        client._ws.close()


@contextlib.contextmanager
def session(server, **kwargs):
    client = policy(server, **kwargs)
    try:
        yield client
    finally:
        close(client)


@contextlib.contextmanager
def raw(server, headers="default"):
    """A plain websockets connection (for frames openpi's client cannot send), opened the way
    openpi's client opens it."""
    conn = websockets.sync.client.connect(
        server.url,
        compression=None,
        max_size=None,
        additional_headers=server.headers if headers == "default" else headers,
        open_timeout=RECV_TIMEOUT_S,
    )
    try:
        yield conn
    finally:
        with contextlib.suppress(Exception):
            conn.close()


def metadata(conn) -> dict:
    frame = conn.recv(timeout=RECV_TIMEOUT_S)
    assert isinstance(frame, bytes), f"the first frame should be binary msgpack metadata, got text {frame!r}"
    meta = msgpack_numpy.unpackb(frame)
    assert isinstance(meta, dict), f"metadata should be a map, got {type(meta).__name__}"
    return meta


def check_actions(reply: dict, meta: dict) -> np.ndarray:
    """`actions` is an ndarray, float32, (chunk, action_dim) as the metadata says, all finite."""
    assert isinstance(reply, dict), f"the reply should be a map, got {type(reply).__name__}"
    assert "actions" in reply, f"the reply has no `actions`: keys {sorted(reply)}"
    actions = reply["actions"]
    assert isinstance(actions, np.ndarray), (
        f"`actions` should decode as an ndarray (bin-keyed msgpack-numpy map), got {type(actions).__name__}"
        + (f" with keys {sorted(actions)}" if isinstance(actions, dict) else "")
    )
    assert actions.dtype == np.float32, f"`actions` dtype {actions.dtype}, want float32"
    assert actions.shape == (meta["chunk"], meta["action_dim"]), (
        f"`actions` shape {actions.shape}, the metadata says chunk {meta['chunk']} x action_dim {meta['action_dim']}"
    )
    assert np.isfinite(actions).all(), f"`actions` has non-finite numbers: {actions}"
    return actions


def healthy(server) -> None:
    """A fresh session still gets actions for a LIBERO request."""
    with session(server) as client:
        check_actions(client.infer(libero_observation()), client.get_server_metadata())
