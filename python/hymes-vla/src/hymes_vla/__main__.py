"""python -m hymes_vla --model {pi0,pi05,smolvla} [--tiny | --full | --checkpoint PATH_OR_ID] ...

Serves the model over hymes-velocity/1 (host/policy/VELOCITY_PROTOCOL.md). The first stdout line
is `listening on ws://HOST:PORT` (flushed), so a parent process can read the port (--port 0 picks a
free one).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys


def parse_camera(text: str):
    from .models import Camera

    name, _, size = text.partition(":")
    if not size:
        return Camera(name)
    try:
        height, width = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"camera {text!r}: expected NAME or NAME:HxW") from None
    return Camera(name, height, width)


def _build(args, models):
    if args.checkpoint:
        return models.build_checkpoint(args.model, args.checkpoint, device=args.device)
    build = models.build_full if args.full else models.build_tiny
    return build(
        args.model,
        cameras=args.camera,
        state_dim=args.state_dim,
        action_dim=args.action_dim,
        seed=args.seed,
        device=args.device,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hymes_vla", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, choices=["pi0", "pi05", "smolvla"])
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--tiny", action="store_true", help="tiny random-weight model (the default)")
    which.add_argument("--full", action="store_true", help="full-size SmolVLA, random weights (timing)")
    which.add_argument("--checkpoint", metavar="PATH_OR_ID", help="a LeRobot checkpoint folder or hub id")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8765, help="0 picks a free port")
    parser.add_argument("--time", default="noise-at-one", choices=["noise-at-one", "noise-at-zero"])
    parser.add_argument("--action-dim", type=int, default=6, help="random models: real action columns")
    parser.add_argument("--state-dim", type=int, default=6, help="random models: state numbers")
    parser.add_argument(
        "--camera",
        action="append",
        type=parse_camera,
        metavar="NAME[:HxW]",
        help="random models: a camera (repeatable; default observation.images.base:224x224)",
    )
    parser.add_argument("--action-space", default="joint-positions",
                        choices=["joint-positions", "ee-delta", "ee-absolute"])
    parser.add_argument("--max-batch", type=int, default=16)
    parser.add_argument("--max-prefixes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0, help="random models: the initialisation seed")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1, ...)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    testing = parser.add_argument_group("testing clients (misbehaviour on purpose; never for serving)")
    testing.add_argument("--delay-ms", type=float, default=0.0, help="delay every velocity reply")
    testing.add_argument("--fault", choices=["malformed", "wrong-shape", "wrong-seq", "non-finite", "close", "exit"],
                         help="replace velocity replies by this fault")
    testing.add_argument("--fault-after", type=int, default=0, metavar="N",
                         help="good velocity replies per connection before the fault")
    args = parser.parse_args(argv)
    if not args.checkpoint:
        # Random models are built from configuration alone; never reach for the hub.
        os.environ.setdefault("HF_HUB_OFFLINE", "1")

    import torch

    from . import models
    from .server import Faults, VelocityService, make_server

    torch.set_num_threads(args.threads)
    # LeRobot prints while it builds; keep stdout's first line for the address.
    with contextlib.redirect_stdout(sys.stderr):
        adapter = _build(args, models)
    service = VelocityService(
        adapter,
        time=args.time,
        action_space=args.action_space,
        max_batch=args.max_batch,
        max_prefixes=args.max_prefixes,
        faults=Faults(args.fault, args.fault_after, args.delay_ms / 1000.0),
    )
    server = make_server(service, args.host, args.port)
    host, port = server.socket.getsockname()[:2]
    print(f"listening on ws://{host}:{port}", flush=True)
    print(f"hymes-vla: {adapter.description}, time {args.time}", file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
