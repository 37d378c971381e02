"""Runs RoboMemArena's `eval_tasks2_26.py`, unmodified, from the outside folder, against hymes.

    run_harness.py --dir DIR [--server ws://HOST:PORT] [--keypoints map|array|off] [--log FILE]
                   --task-id N [the harness's own flags: --num-trials-per-task K --max-steps S
                   --seed S --replan-steps R --adapter-spec F.py:build_adapter --adapter-kwargs JSON]

`scripts/robomemarena-eval` runs it in the LIBERO venv with the fork laid over LIBERO
(`scripts/setup-robomemarena` makes DIR). It prepares what the harness cannot do itself (fork.py:
the laid fork first on `sys.path`, `libero`'s names in `libero.libero`, the environment without
camera observations), then runs the harness's file with `runpy.run_path(...,
run_name="__main__")` and its own argument list. Without `--adapter-spec` the adapter is
hymes_adapter.py's, told `--server`, `--keypoints` and `--log` through `--adapter-kwargs`.

The harness logs its results (`Final result - average stage success rate = X%`: CSR; `Final result
- BDDL goal success rate: k/n (p%)`: TSR); this reads them back and ends with one line:

    robomemarena: task 6, 1 trials of at most 50 steps, seed 100: CSR 33.3 %, TSR 0.0 % (0/1); \
        episodes failed by an exception: 0; protocol: no camera observations ...

It exits 2 on bad input, 1 when the harness printed no result or an episode failed by an exception
(the harness catches those and scores the episode; a policy server's error is one of them).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import runpy
import sys

import fork

HERE = os.path.dirname(os.path.abspath(__file__))
CSR = re.compile(r"Final result - average stage success rate = ([0-9.]+)%")
TSR = re.compile(r"Final result - BDDL goal success rate: (\d+)/(\d+) \(([0-9.]+)%\)")


class Results(logging.Handler):
    """Keeps the harness's result lines and counts its failed episodes."""

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.csr: float | None = None
        self.tsr: tuple[int, int, float] | None = None
        self.failed: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if m := CSR.search(text):
            self.csr = float(m.group(1))
        elif m := TSR.search(text):
            self.tsr = (int(m.group(1)), int(m.group(2)), float(m.group(3)))
        elif text.startswith("Episode failed"):
            self.failed.append(text)


def harness_value(args: list[str], flag: str) -> str | None:
    for i, a in enumerate(args):
        if a == flag and i + 1 < len(args):
            return args[i + 1]
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return None


def fail(message: str) -> int:
    print(f"robomemarena: {message}", file=sys.stderr)
    return 2


def main() -> int:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--dir", required=True)
    parser.add_argument("--server", default="ws://127.0.0.1:8000")
    parser.add_argument("--keypoints", default="map", choices=("map", "array", "off"))
    parser.add_argument("--log")
    ours, harness = parser.parse_known_args()
    arena = os.path.realpath(os.path.join(ours.dir, "outside"))
    _, scripts, bddl_dir = fork.paths(ours.dir, arena)
    script = os.path.join(scripts, "eval_tasks2_26.py")
    if not os.path.isfile(script):
        return fail(f"the harness is not at {script} (run scripts/setup-robomemarena)")

    task = harness_value(harness, "--task-id")
    if task is None:
        return fail("give --task-id N: a RoboMemArena task from 2 to 26 (the paper's: 2 3 6 8 9 18 20 21 23 24 25 26)")
    try:
        task_id = int(task)
        fork.task_bddl(bddl_dir, task_id)
    except ValueError as exc:
        return fail(f"--task-id {task}: {exc}" if str(exc) else f"--task-id {task} is not a number")
    if task_id == 1:
        return fail("--task-id 1: eval_tasks2_26.py runs tasks 2 to 26 (task 1 has its own eval_task1_only.py)")

    if harness_value(harness, "--adapter-spec") is None:
        kwargs = {"server": ours.server, "keypoints": ours.keypoints}
        if ours.log:
            kwargs["log"] = os.path.abspath(ours.log)
        if harness_value(harness, "--adapter-kwargs") is not None:
            return fail("--adapter-kwargs goes with --adapter-spec; for hymes' adapter use --server, --keypoints, --log")
        harness += ["--adapter-spec", os.path.join(HERE, "hymes_adapter.py") + ":build_adapter"]
        harness += ["--adapter-kwargs", json.dumps(kwargs)]

    # The harness's own logging.basicConfig is then a no-op: the same format, plus our reader.
    logging.basicConfig(level=logging.INFO)
    results = Results()
    logging.getLogger().addHandler(results)
    fork.prepare(ours.dir, arena)
    fork.without_cameras()
    print(f"robomemarena: protocol: {fork.PROTOCOL}", flush=True)
    sys.argv = [script] + harness
    runpy.run_path(script, run_name="__main__")

    trials = harness_value(harness, "--num-trials-per-task") or "1"
    steps = harness_value(harness, "--max-steps") or "3000"
    seed = harness_value(harness, "--seed") or "100"
    if results.csr is None or results.tsr is None:
        print(f"robomemarena: FAILED: the harness printed no CSR/TSR result for task {task_id}", flush=True)
        return 1
    k, n, pct = results.tsr
    print(
        f"robomemarena: task {task_id}, {trials} trials of at most {steps} steps, seed {seed}: "
        f"CSR {results.csr:.1f} %, TSR {pct:.1f} % ({k}/{n}); "
        f"episodes failed by an exception: {len(results.failed)}; protocol: {fork.PROTOCOL}",
        flush=True,
    )
    if results.failed:
        print(f"robomemarena: FAILED: {len(results.failed)} episodes raised: {results.failed[0]}", flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
