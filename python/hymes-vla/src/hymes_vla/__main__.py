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
    parser.add_argument("--action-dim", type=int, default=None,
                        help="random models: real action columns (6; 7 under --libero)")
    parser.add_argument("--state-dim", type=int, default=None,
                        help="random models: state numbers (6; 8 under --libero)")
    parser.add_argument(
        "--camera",
        action="append",
        type=parse_camera,
        metavar="NAME[:HxW]",
        help="random models: a camera (repeatable; default observation.images.base:224x224)",
    )
    parser.add_argument("--action-space", default=None,
                        choices=["joint-positions", "ee-delta", "ee-absolute"],
                        help="what the action columns are (joint-positions; ee-delta under --libero)")
    parser.add_argument("--delta-scale-m", type=float, default=None, metavar="M",
                        help="ee-delta: metres per action unit, sent in the metadata (hymes serve needs it)")
    parser.add_argument("--gripper", default=None, metavar="INDEX:CLOSED:OPEN",
                        help="the gripper column and its values, sent in the metadata (hymes serve needs it "
                             "for ee-delta), e.g. 6:1:-1")
    parser.add_argument("--libero", action="store_true",
                        help="LIBERO's convention, as LeRobot's LIBERO env and policies have it: ee-delta, "
                             "7 actions (xyz, axis-angle, gripper at 6: +1 closed, -1 open), 0.01 m a unit, "
                             "and for random models state 8 and the cameras observation.images.image and "
                             "observation.images.image2 (agentview, wrist); explicit options win")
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
    from .server import Gripper

    if args.libero:
        defaults = {"action_space": "ee-delta", "delta_scale_m": 0.01, "gripper": "6:1:-1",
                    "action_dim": 7, "state_dim": 8}
        if args.camera is None and not args.checkpoint:
            args.camera = [parse_camera("observation.images.image"), parse_camera("observation.images.image2")]
    else:
        defaults = {"action_space": "joint-positions", "action_dim": 6, "state_dim": 6}
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    try:
        gripper = Gripper.parse(args.gripper) if args.gripper else None
    except ValueError as err:
        parser.error(str(err))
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
    try:
        service = VelocityService(
            adapter,
            time=args.time,
            action_space=args.action_space,
            max_batch=args.max_batch,
            max_prefixes=args.max_prefixes,
            faults=Faults(args.fault, args.fault_after, args.delay_ms / 1000.0),
            delta_scale_m=args.delta_scale_m,
            gripper=gripper,
        )
    except ValueError as err:
        parser.error(str(err))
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
