"""Checks a wiretap log (wiretap.py) of openpi's LIBERO client against a policy server.

    python check.py wire.jsonl [--episodes N] [--target-z Z | --min-rise-m 0.01]

Fails (exit 1, each problem named) unless:
- every request had LIBERO's schema: `observation/image` and `observation/wrist_image` uint8
  (224, 224, 3), `observation/state` float64 (8,), `prompt` str, nothing else;
- every reply's `actions` was float32 (chunk, 7) with chunk >= 5 (main.py's replan_steps);
- the server's only text frames were "hymes: episode ended ..." (anything else is an error it
  raised on a real client's frame);
- there were N episodes (when --episodes is given);
- in every episode of two or more requests, the end-effector height (state[2]) moved toward
  --target-z (the last request's z nearer to it than the first's), or, without a target, rose by
  at least --min-rise-m.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys

LIBERO_SCHEMA = {
    "observation/image": "uint8[224, 224, 3]",
    "observation/wrist_image": "uint8[224, 224, 3]",
    "observation/state": "float64[8]",
    "prompt": "str",
}


def episodes(records):
    """(conn, episode) -> list of request states in order. The episode is the server's
    `hymes.episode` from the reply when present, else counted from "episode ended" frames and
    prompt changes on that connection."""
    out = collections.OrderedDict()
    pending = {}  # conn -> the request waiting for its reply
    counted = collections.defaultdict(lambda: [0, None, True])  # conn -> [episode, prompt, ended]
    for r in records:
        conn = r["conn"]
        if r["dir"] == "request":
            pending[conn] = r
        elif r["dir"] in ("reply", "error"):
            request = pending.pop(conn, None)
            if r["dir"] == "error" or request is None or "state" not in request:
                if r["dir"] == "error" and r["text"].startswith("hymes: episode ended"):
                    counted[conn][2] = True
                continue
            ep = counted[conn]
            if ep[2] or request.get("prompt") != ep[1]:
                ep[0], ep[1], ep[2] = ep[0] + 1, request.get("prompt"), False
            key = (conn, r.get("hymes", {}).get("episode", ep[0]))
            out.setdefault(key, []).append((request["state"], request.get("prompt"), r.get("hymes", {})))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log")
    ap.add_argument("--episodes", type=int, default=None, help="how many episodes main.py should have run")
    ap.add_argument("--target-z", type=float, default=None, help="the height the program lifts the end effector to (m)")
    ap.add_argument("--min-rise-m", type=float, default=0.01, help="without --target-z: the least rise per episode")
    args = ap.parse_args()
    records = [json.loads(line) for line in open(args.log) if line.strip()]
    problems = []

    requests = [r for r in records if r["dir"] == "request"]
    replies = [r for r in records if r["dir"] == "reply"]
    metadata = [r["metadata"] for r in records if r["dir"] == "metadata"]
    errors = [r["text"] for r in records if r["dir"] == "error"]
    refused = [r for r in records if r["dir"] == "refused"]
    if refused:
        problems.append(f"the server refused {len(refused)} connection(s): {refused[0]['reason']}")
    if not metadata:
        problems.append("no metadata frame: main.py never connected")
    for m in metadata:
        if m.get("action_space") not in (None, "ee-delta"):
            problems.append(f"LIBERO needs EE-delta actions, the server says {m.get('action_space')!r}")
    if not requests:
        problems.append("no requests recorded")
    schemas = collections.Counter(json.dumps(r.get("schema", r.get("text", r.get("undecodable"))), sort_keys=True) for r in requests)
    for schema, count in schemas.items():
        if json.loads(schema) != LIBERO_SCHEMA:
            problems.append(f"{count} request(s) with schema {schema}, want {json.dumps(LIBERO_SCHEMA, sort_keys=True)}")
    shapes = collections.Counter(
        f"{r['actions']['dtype']}{r['actions']['shape']}" if "actions" in r else f"no actions: {r.get('schema')}"
        for r in replies
    )
    bad_replies = [r for r in replies if not (
        r.get("actions", {}).get("dtype") == "float32"
        and len(r["actions"]["shape"]) == 2
        and r["actions"]["shape"][0] >= 5
        and r["actions"]["shape"][1] == 7
    )]
    if bad_replies:
        problems.append(f"{len(bad_replies)} repl(ies) without float32 (>=5, 7) actions, e.g. {bad_replies[0].get('actions', bad_replies[0].get('schema'))}")
    ended = [e for e in errors if e.startswith("hymes: episode ended")]
    other = [e for e in errors if not e.startswith("hymes: episode ended")]
    if other:
        problems.append(f"{len(other)} error frame(s) from the server, e.g. {other[0][:300]!r}")

    eps = episodes(records)
    if args.episodes is not None and len(eps) != args.episodes:
        problems.append(f"{len(eps)} episodes, want {args.episodes}")
    moved = 0
    print(f"{'conn':>4} {'ep':>3} {'reqs':>4} {'z first':>8} {'z last':>8}  prompt")
    for (conn, ep), rows in eps.items():
        z0, z1 = rows[0][0][2], rows[-1][0][2]
        print(f"{conn:>4} {ep:>3} {len(rows):>4} {z0:8.3f} {z1:8.3f}  {rows[0][1]}")
        if len(rows) < 2:
            continue
        if args.target_z is not None:
            ok = abs(z1 - args.target_z) < abs(z0 - args.target_z)
            want = f"toward the target {args.target_z:.3f} m"
        else:
            ok = z1 - z0 >= args.min_rise_m
            want = f"up by {args.min_rise_m} m or more"
        moved += ok
        if not ok:
            problems.append(f"conn {conn} episode {ep}: z went {z0:.3f} -> {z1:.3f} m, want {want}")

    print(f"requests {len(requests)}, replies {len(replies)}, episode ends {len(ended)}, episodes {len(eps)}")
    print(f"request schemas: {dict(schemas)}")
    print(f"reply actions: {dict(shapes)}")
    for p in problems:
        print(f"PROBLEM: {p}")
    steered = sum(1 for rows in eps.values() if len(rows) >= 2)
    print(f"libero: {moved} of {steered} episodes moved the end effector as the program steers; "
          f"{'FAILED: ' + str(len(problems)) + ' problem(s)' if problems else 'ok'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
