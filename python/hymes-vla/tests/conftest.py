"""Shared fixtures: each tiny model is built once per session and served by in-process servers
(one per time convention and limit set) on free ports; tests talk to them through a real websocket
client, never to the adapter directly."""

from __future__ import annotations

import os
import threading

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from hymes_vla import protocol as p

MAX_BATCH = 4
MAX_PREFIXES = 3


class Client:
    """A minimal hymes-velocity/1 client: reads the metadata, then one reply per request."""

    def __init__(self, url: str):
        from websockets.sync.client import connect

        self.ws = connect(url, compression=None, max_size=None, proxy=None, open_timeout=30, legacy=True)
        self.metadata = p.unpack(self.ws.recv(timeout=30))
        self.seq = 0

    def send_raw(self, frame) -> dict:
        self.ws.send(frame)
        return p.unpack(self.ws.recv(timeout=60))

    def request(self, message: dict, seq: int | None = None) -> dict:
        self.seq += 1
        message = {**message, "seq": self.seq if seq is None else seq}
        return self.send_raw(p.pack(message))

    def close(self):
        self.ws.close()


def observation(meta: dict, batch: int, seed: int = 0) -> dict:
    """A `prefix` request's payload for this metadata: random frames and state, B prompts."""
    rng = np.random.default_rng(seed)
    images = {
        cam["name"]: rng.integers(0, 256, (batch, cam["height"], cam["width"], 3), dtype=np.uint8)
        for cam in meta["images"]
    }
    state = rng.uniform(-1, 1, (batch, meta["state_dim"])).astype(np.float32)
    prompts = ["pick up the red cube", "reach the blue target", "open the jaw", "stay"][:batch]
    return {"type": "prefix", "images": images, "state": state, "prompt": prompts}


class Servers:
    def __init__(self):
        self.adapters = {}
        self.locks = {}
        self.running = {}

    def adapter(self, kind: str):
        if kind not in self.adapters:
            import torch

            from hymes_vla import models

            torch.set_num_threads(1)
            self.adapters[kind] = models.build_tiny(kind)
            self.locks[kind] = threading.Lock()
        return self.adapters[kind]

    def url(self, kind: str, time: str = "noise-at-one") -> str:
        key = (kind, time)
        if key not in self.running:
            from hymes_vla.server import VelocityService, serve_in_background

            service = VelocityService(
                self.adapter(kind),
                time=time,
                max_batch=MAX_BATCH,
                max_prefixes=MAX_PREFIXES,
                lock=self.locks[kind],
            )
            self.running[key] = serve_in_background(service)
        return f"ws://127.0.0.1:{self.running[key][1]}"

    def shutdown(self):
        for server, _ in self.running.values():
            server.shutdown()


@pytest.fixture(scope="session")
def servers():
    s = Servers()
    yield s
    s.shutdown()


@pytest.fixture
def connect(servers):
    opened = []

    def make(kind: str, time: str = "noise-at-one") -> Client:
        client = Client(servers.url(kind, time))
        opened.append(client)
        return client

    yield make
    for client in opened:
        client.close()
