"""Times one model through the protocol: the prefix and the velocity step, in the model alone and
as a round trip over a localhost websocket, and the round trip with a stand-in model that answers
zeros at once (the transport's own cost: msgpack, the websocket, the checks).

    python -m hymes_vla.bench --model smolvla --tiny            # transport round trip, tiny model
    python -m hymes_vla.bench --model smolvla --full --repeat 5 # full-size SmolVLA, random weights
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from types import SimpleNamespace


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hymes_vla.bench")
    parser.add_argument("--model", default="smolvla", choices=["pi0", "pi05", "smolvla"])
    parser.add_argument("--full", action="store_true", help="full-size SmolVLA (else tiny)")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=30, help="velocity calls timed (after one warm-up)")
    parser.add_argument("--prefixes", type=int, default=3, help="prefix passes timed")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    import numpy as np
    import torch

    from . import models
    from . import protocol as p
    from .server import VelocityService, serve_in_background

    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        adapter = (models.build_full if args.full else models.build_tiny)(args.model, device=args.device)
    build_s = time.perf_counter() - started
    params = sum(t.numel() for t in adapter.policy.parameters())
    server, port = serve_in_background(VelocityService(adapter, max_batch=max(16, args.batch)))

    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None, proxy=None, legacy=True)
    meta = p.unpack(ws.recv())
    rng = np.random.default_rng(0)
    b = args.batch
    request = {
        "type": "prefix",
        "images": {c["name"]: rng.integers(0, 256, (b, c["height"], c["width"], 3), dtype=np.uint8)
                   for c in meta["images"]},
        "state": rng.standard_normal((b, meta["state_dim"])).astype(np.float32),
        "prompt": ["pick up the cube"] * b,
    }
    seq = 0

    def call(message):
        nonlocal seq
        seq += 1
        ws.send(p.pack({**message, "seq": seq}))
        reply = p.unpack(ws.recv())
        assert reply.get("type") != "error", reply
        return reply

    def timed(fn, n):
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        return out

    x = rng.standard_normal((b, meta["chunk"], meta["padded_dim"])).astype(np.float32)
    t = np.full(b, 0.5, np.float32)
    prefix = call(request)["prefix"]
    handle = adapter.prefix(request["images"], request["state"], prompt=request["prompt"])
    call({"type": "velocity", "prefix": prefix, "x": x, "t": t})  # warm-up
    prefix_wire = timed(lambda: call(request), args.prefixes)
    prefix_model = timed(lambda: adapter.prefix(request["images"], request["state"], prompt=request["prompt"]),
                         args.prefixes)
    velocity_wire = timed(lambda: call({"type": "velocity", "prefix": prefix, "x": x, "t": t}), args.repeat)
    velocity_model = timed(lambda: adapter.velocity(handle, x, t), args.repeat)
    ws.close()
    server.shutdown()

    # The transport alone: the same metadata and arrays, a model that answers zeros at once.
    class Null:
        def __init__(self, real):
            self.real = real
            self.cameras, self.state_dim = real.cameras, real.state_dim
            self.chunk, self.padded_dim = real.chunk, real.padded_dim

        def metadata(self):
            return self.real.metadata()

        def prefix(self, images, state, **_):
            return SimpleNamespace(batch=state.shape[0])

        def velocity(self, handle, x, t):
            return np.zeros_like(x)

    server, port = serve_in_background(VelocityService(Null(adapter), max_batch=max(16, args.batch)))
    ws = connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None, proxy=None, legacy=True)
    p.unpack(ws.recv())
    prefix = call(request)["prefix"]
    call({"type": "velocity", "prefix": prefix, "x": x, "t": t})
    velocity_null = timed(lambda: call({"type": "velocity", "prefix": prefix, "x": x, "t": t}), max(args.repeat, 200))
    ws.close()
    server.shutdown()

    ms = lambda xs: f"median {statistics.median(xs) * 1e3:.2f} ms (min {min(xs) * 1e3:.2f}, n {len(xs)})"  # noqa: E731
    print(f"model: {adapter.description}; {params:,} parameters; built in {build_s:.1f} s; "
          f"batch {b}; torch threads {torch.get_num_threads()}; device {args.device}")
    print(f"prefix, model alone:      {ms(prefix_model)}")
    print(f"prefix, round trip:       {ms(prefix_wire)}")
    print(f"velocity, model alone:    {ms(velocity_model)}")
    print(f"velocity, round trip:     {ms(velocity_wire)}")
    print(f"velocity, no model:       {ms(velocity_null)} (the transport alone: a stand-in answering zeros)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
