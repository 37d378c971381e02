"""A recording relay between an openpi client and a policy server: what crossed the wire, per frame.

    python wiretap.py --upstream ws://127.0.0.1:8000 --log wire.jsonl [--host 127.0.0.1] [--port 0]

It prints `wiretap: listening on ws://HOST:PORT` first; point the client there. Each client
connection gets its own upstream connection (the client's Authorization header is passed on), and
every frame is forwarded unchanged, in order, binary as binary and text as text. Each frame is also
written to the log as one JSON line: `conn`, `dir` ("metadata", "request", "reply", "error" for a
text frame from the server, "close"), and for requests the schema (key -> dtype[shape] or type) and
the state; for replies the actions' dtype and shape and the server's `hymes` map. So a test asserts
on what the server was sent and answered without knowing the server's own trace format.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json

import numpy as np
import websockets
from openpi_client import msgpack_numpy
from websockets.asyncio.client import connect
from websockets.asyncio.server import serve


def describe(value):
    """The schema of a decoded msgpack value: ndarrays as 'dtype[d0, d1]', maps recursively."""
    if isinstance(value, np.ndarray):
        return f"{value.dtype}{list(value.shape)}"
    if isinstance(value, dict):
        return {str(k): describe(v) for k, v in value.items()}
    return type(value).__name__


def plain(value):
    """JSON-able copy of a decoded reply's small parts."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    return value


def request_record(frame: bytes) -> dict:
    try:
        obs = msgpack_numpy.unpackb(frame)
    except Exception as e:  # the relay records what it cannot decode, and still forwards it
        return {"undecodable": str(e), "bytes": len(frame)}
    if not isinstance(obs, dict):
        return {"schema": describe(obs), "bytes": len(frame)}
    record = {"schema": describe(obs), "bytes": len(frame)}
    state = obs.get("observation/state")
    if isinstance(state, np.ndarray) and state.dtype.kind == "f":
        record["state"] = state.astype(float).tolist()
    if isinstance(obs.get("prompt"), str):
        record["prompt"] = obs["prompt"]
    return record


def reply_record(frame: bytes) -> dict:
    try:
        reply = msgpack_numpy.unpackb(frame)
    except Exception as e:
        return {"undecodable": str(e), "bytes": len(frame)}
    if not isinstance(reply, dict):
        return {"schema": describe(reply)}
    record = {"schema": describe(reply)}
    actions = reply.get("actions")
    if isinstance(actions, np.ndarray):
        record["actions"] = {"dtype": str(actions.dtype), "shape": list(actions.shape), "first": plain(actions[:1])}
    if "hymes" in reply:
        record["hymes"] = plain(reply["hymes"])
    return record


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--upstream", required=True, help="ws://HOST:PORT of the policy server")
    ap.add_argument("--log", required=True, help="JSON-lines file to append the frames to")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    args = ap.parse_args()
    log = open(args.log, "a", buffering=1)
    ids = itertools.count(1)

    def write(**record):
        log.write(json.dumps(record) + "\n")

    async def relay(client):
        conn = next(ids)
        auth = client.request.headers.get("Authorization")
        headers = {"Authorization": auth} if auth else None
        try:
            upstream = await connect(args.upstream, compression=None, max_size=None, additional_headers=headers)
        except Exception as e:
            write(conn=conn, dir="refused", reason=f"{type(e).__name__}: {e}")
            await client.close(1011, "wiretap: upstream refused")
            return
        first = True

        async def down():  # server -> client
            nonlocal first
            async for frame in upstream:
                if isinstance(frame, str):
                    write(conn=conn, dir="error", text=frame)
                elif first:
                    write(conn=conn, dir="metadata", metadata=plain(msgpack_numpy.unpackb(frame)))
                else:
                    write(conn=conn, dir="reply", **reply_record(frame))
                first = False
                await client.send(frame)

        async def up():  # client -> server
            async for frame in client:
                if isinstance(frame, str):
                    write(conn=conn, dir="request", text=frame)
                else:
                    write(conn=conn, dir="request", **request_record(frame))
                await upstream.send(frame)

        tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
        try:
            done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
            for task in done:
                if task.exception() and not isinstance(task.exception(), websockets.ConnectionClosed):
                    write(conn=conn, dir="close", reason=f"{type(task.exception()).__name__}: {task.exception()}")
        finally:
            write(conn=conn, dir="close")
            await upstream.close()
            await client.close()

    async def run():
        async with serve(relay, args.host, args.port, compression=None, max_size=None, ping_interval=None) as server:
            port = server.sockets[0].getsockname()[1]
            print(f"wiretap: listening on ws://{args.host}:{port}", flush=True)
            await asyncio.get_running_loop().create_future()

    asyncio.run(run())


if __name__ == "__main__":
    main()
