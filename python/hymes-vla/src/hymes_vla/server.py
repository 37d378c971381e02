"""The hymes-velocity/1 server: websockets' sync server, a thread per connection, one lock around
the model. Each connection holds its own prefixes (at most `max_prefixes`; one more evicts the
oldest)."""

from __future__ import annotations

import math
import os
import threading
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from time import sleep
from typing import Any

import numpy as np

from . import protocol as p
from .models import Adapter

NOISE_AT_ONE = "noise-at-one"
NOISE_AT_ZERO = "noise-at-zero"
TIMES = (NOISE_AT_ONE, NOISE_AT_ZERO)

# Frames up to this size are read and answered `too-large` when over p.MAX_FRAME; a frame over it
# closes the connection (websocket close 1009) instead of being buffered.
READ_LIMIT = 2 * p.MAX_FRAME


@dataclass(frozen=True)
class Gripper:
    """Which action column is the gripper, and its closed and open values (LIBERO: 6, +1, -1)."""

    index: int
    closed: float
    open: float

    @staticmethod
    def parse(text: str) -> "Gripper":
        """`INDEX:CLOSED:OPEN`, e.g. `6:1:-1`."""
        parts = text.split(":")
        try:
            index, closed, open_ = int(parts[0]), float(parts[1]), float(parts[2])
        except (ValueError, IndexError):
            raise ValueError(f"gripper {text!r}: expected INDEX:CLOSED:OPEN, e.g. 6:1:-1") from None
        if len(parts) != 3:
            raise ValueError(f"gripper {text!r}: expected INDEX:CLOSED:OPEN, e.g. 6:1:-1")
        return Gripper(index, closed, open_)

    def check(self, action_dim: int) -> None:
        if not 0 <= self.index < action_dim:
            raise ValueError(f"gripper index {self.index} is outside the {action_dim} action columns")
        if not (math.isfinite(self.closed) and math.isfinite(self.open)) or self.closed == self.open:
            raise ValueError(f"gripper closed {self.closed} and open {self.open} must be finite and differ")

    def metadata(self) -> dict[str, Any]:
        return {"index": self.index, "closed": float(self.closed), "open": float(self.open)}


class VelocityService:
    """The protocol's logic over one adapter, independent of the transport (one per server)."""

    def __init__(
        self,
        adapter: Adapter,
        time: str = NOISE_AT_ONE,
        action_space: str = "joint-positions",
        max_batch: int = 16,
        max_prefixes: int = 8,
        lock: threading.Lock | None = None,
        faults: "Faults | None" = None,
        delta_scale_m: float | None = None,
        gripper: "Gripper | None" = None,
    ):
        if time not in TIMES:
            raise ValueError(f"time must be one of {TIMES}")
        if delta_scale_m is not None and not (math.isfinite(delta_scale_m) and 0.0 < delta_scale_m <= 1.0):
            raise ValueError(f"delta_scale_m {delta_scale_m} is not metres per action unit in (0, 1]")
        if gripper is not None:
            gripper.check(adapter.action_dim)
        self.delta_scale_m = delta_scale_m
        self.gripper = gripper
        self.faults = faults or Faults()
        self.adapter = adapter
        self.time = time
        self.action_space = action_space
        self.max_batch = max_batch
        self.max_prefixes = max_prefixes
        self.lock = lock or threading.Lock()

    def metadata(self) -> dict[str, Any]:
        meta = {"type": "metadata", "protocol": p.PROTOCOL, "version": p.VERSION}
        meta.update(self.adapter.metadata())
        meta.update(
            {
                "time": self.time,
                "action_space": self.action_space,
                "max_batch": self.max_batch,
                "max_prefixes": self.max_prefixes,
            }
        )
        # The EE-delta convention (optional keys): what a bare ws:// address cannot tell
        # `hymes serve`'s LIBERO adapter.
        if self.delta_scale_m is not None:
            meta["delta_scale_m"] = float(self.delta_scale_m)
        if self.gripper is not None:
            meta["gripper"] = self.gripper.metadata()
        return meta

    def session(self) -> "Session":
        return Session(self)


class Session:
    """One connection's state: its prefixes, by id, oldest first."""

    def __init__(self, service: VelocityService):
        self.service = service
        self.adapter = service.adapter
        self.prefixes: OrderedDict[int, Any] = OrderedDict()
        self.next_id = 1

    def handle_frame(self, frame: Any) -> dict[str, Any]:
        """One request frame -> its reply (an `error` reply for anything refused or raised)."""
        seq = None
        try:
            message = p.unpack(frame)
            seq = p.request_seq(message)
            return self.handle(message, seq)
        except p.ProtocolError as err:
            return p.error(err.code, err.message, err.seq if err.seq is not None else seq)
        except Exception as err:  # the model raised
            detail = traceback.format_exception_only(type(err), err)[-1].strip()
            return p.error(p.INTERNAL, detail, seq)

    def handle(self, message: dict[str, Any], seq: int | None) -> dict[str, Any]:
        kind = message.get("type")
        if not isinstance(kind, str):
            raise p.ProtocolError(p.BAD_REQUEST, "a request needs a str `type`", seq)
        handler = {
            "prefix": self._prefix,
            "velocity": self._velocity,
            "sample": self._sample,
            "release": self._release,
        }.get(kind)
        if handler is None:
            raise p.ProtocolError(p.BAD_REQUEST, f"unknown request type {kind!r}", seq)
        seq = p.get_int(message, "seq", seq)
        return handler(message, seq)

    # -- requests ------------------------------------------------------------------------------

    def _prefix(self, message: dict[str, Any], seq: int) -> dict[str, Any]:
        a = self.adapter
        images = message.get("images")
        if not isinstance(images, dict):
            raise p.ProtocolError(p.BAD_REQUEST, "`images` must be a map of camera name -> |u1 [B, H, W, 3]", seq)
        state = p.get_array(message, "state", "<f4", (None, a.state_dim), seq)
        batch = state.shape[0]
        if batch < 1:
            raise p.ProtocolError(p.SHAPE, "`state`: a batch needs at least one row", seq)
        if batch > self.service.max_batch:
            raise p.ProtocolError(p.TOO_LARGE, f"batch {batch} is over max_batch {self.service.max_batch}", seq)
        pixels = {}
        for camera in a.cameras:
            if camera.name not in images:
                raise p.ProtocolError(p.BAD_REQUEST, f"`images` lacks camera {camera.name!r}", seq)
            pixels[camera.name] = p.get_array(
                images, camera.name, "|u1", (batch, camera.height, camera.width, 3), seq, where=images
            )
        unknown = sorted(set(images) - {c.name for c in a.cameras}, key=str)
        if unknown:
            raise p.ProtocolError(p.BAD_REQUEST, f"`images` has cameras the model does not read: {unknown}", seq)
        prompt = tokens = mask = None
        if "tokens" in message:
            tokens = p.get_array(message, "tokens", "<i8", (batch, None), seq)
            mask = p.get_array(message, "token_mask", "|b1", tokens.shape, seq)
        else:
            prompt = message.get("prompt")
            if not isinstance(prompt, list) or not all(isinstance(s, str) for s in prompt):
                raise p.ProtocolError(p.BAD_REQUEST, "`prompt` must be a list of B str (or send `tokens`)", seq)
            if len(prompt) != batch:
                raise p.ProtocolError(p.SHAPE, f"`prompt`: expected {batch} str, got {len(prompt)}", seq)
        with self.service.lock:
            started = time.perf_counter()
            handle = a.prefix(pixels, state, prompt=prompt, tokens=tokens, token_mask=mask)
            model_ms = 1e3 * (time.perf_counter() - started)
        ident = self.next_id
        self.next_id += 1
        self.prefixes[ident] = handle
        while len(self.prefixes) > self.service.max_prefixes:
            self.prefixes.popitem(last=False)
        return {"type": "prefix", "seq": seq, "prefix": ident, "batch": batch, "model_ms": model_ms}

    def _lookup(self, message: dict[str, Any], seq: int):
        ident = p.get_int(message, "prefix", seq)
        handle = self.prefixes.get(ident)
        if handle is None:
            raise p.ProtocolError(p.UNKNOWN_PREFIX, f"prefix {ident} is not held on this connection", seq)
        return handle

    def _chunk_shape(self, handle) -> tuple[int, int, int]:
        return (handle.batch, self.adapter.chunk, self.adapter.padded_dim)

    def _velocity(self, message: dict[str, Any], seq: int) -> dict[str, Any]:
        handle = self._lookup(message, seq)
        x = p.get_array(message, "x", "<f4", self._chunk_shape(handle), seq)
        t = p.get_array(message, "t", "<f4", (handle.batch,), seq)
        if self.service.time == NOISE_AT_ZERO:
            t = (np.float32(1.0) - t).astype(np.float32)  # tau -> LeRobot's t
        with self.service.lock:
            started = time.perf_counter()
            v = self.adapter.velocity(handle, x, t)
            model_ms = 1e3 * (time.perf_counter() - started)
        if self.service.time == NOISE_AT_ZERO:
            v = -v  # LeRobot's u = eps - a -> the paper's v = a - eps
        return {"type": "velocity", "seq": seq, "v": np.ascontiguousarray(v, dtype=np.float32), "model_ms": model_ms}

    def _sample(self, message: dict[str, Any], seq: int) -> dict[str, Any]:
        handle = self._lookup(message, seq)
        noise = p.get_array(message, "noise", "<f4", self._chunk_shape(handle), seq)
        with self.service.lock:
            started = time.perf_counter()
            actions = self.adapter.sample(handle, noise)
            model_ms = 1e3 * (time.perf_counter() - started)
        return {
            "type": "chunk",
            "seq": seq,
            "actions": np.ascontiguousarray(actions, dtype=np.float32),
            "model_ms": model_ms,
        }

    def _release(self, message: dict[str, Any], seq: int) -> dict[str, Any]:
        ident = p.get_int(message, "prefix", seq)
        self.prefixes.pop(ident, None)
        return {"type": "released", "seq": seq}


# ---------------------------------------------------------------------------------------------
# Transport


FAULTS = ("malformed", "wrong-shape", "wrong-seq", "non-finite", "close", "exit")


@dataclass
class Faults:
    """Misbehaviour on purpose, for testing clients (hymes' failure handling), never for serving:
    each velocity reply is delayed by `delay_s`; after `after` good velocity replies on a
    connection, every further one is replaced by the fault `kind`:

    - malformed: a frame that is not msgpack; wrong-shape: v with one column too few;
      wrong-seq: the reply's seq off by one; non-finite: v with a NaN;
    - close: the server closes the connection instead of replying;
    - exit: the whole server process exits (status 3) instead of replying, as if killed.
    """

    kind: str | None = None
    after: int = 0
    delay_s: float = 0.0

    def __post_init__(self):
        if self.kind is not None and self.kind not in FAULTS:
            raise ValueError(f"fault must be one of {FAULTS}")


def _connection_handler(service: VelocityService):
    from websockets.exceptions import ConnectionClosed

    faults = service.faults

    def handler(connection) -> None:
        session = service.session()
        velocities = 0
        try:
            connection.send(p.pack(service.metadata()))
            for frame in connection:
                reply = session.handle_frame(frame)
                if reply.get("type") == "velocity":
                    velocities += 1
                    if faults.delay_s:
                        sleep(faults.delay_s)
                    if faults.kind is not None and velocities > faults.after:
                        if faults.kind == "malformed":
                            connection.send(b"\xc1 not msgpack")
                            continue
                        if faults.kind == "close":
                            connection.close()
                            return
                        if faults.kind == "exit":
                            os._exit(3)
                        if faults.kind == "wrong-shape":
                            reply["v"] = np.ascontiguousarray(reply["v"][..., :-1])
                        elif faults.kind == "wrong-seq":
                            reply["seq"] += 1
                        elif faults.kind == "non-finite":
                            reply["v"].flat[0] = np.nan
                connection.send(p.pack(reply))
        except ConnectionClosed:
            pass
        finally:
            session.prefixes.clear()

    return handler


def make_server(service: VelocityService, host: str = "127.0.0.1", port: int = 0):
    """A websockets sync server (not yet serving); its port is `server.socket.getsockname()[1]`."""
    from websockets.sync.server import serve

    return serve(
        _connection_handler(service),
        host,
        port,
        compression=None,
        max_size=READ_LIMIT,
        # No keepalive pings: a client busy between requests need not answer them; it has its own
        # timeouts.
        ping_interval=None,
    )


def serve_in_background(service: VelocityService, host: str = "127.0.0.1", port: int = 0):
    """Start serving on a daemon thread; returns (server, port). `server.shutdown()` stops it."""
    server = make_server(service, host, port)
    thread = threading.Thread(target=server.serve_forever, name="hymes-vla", daemon=True)
    thread.start()
    return server, server.socket.getsockname()[1]
