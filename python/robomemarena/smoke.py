"""Builds and steps RoboMemArena's tasks headless, each as its harness builds it.

Run by `scripts/setup-robomemarena --smoke` (which sets LIBERO_CONFIG_PATH, MUJOCO_GL=egl and the
path): each task's BDDL from the outside folder, `OffScreenRenderEnv` with the harness's arguments
(256x256, control at 20 Hz), reset, then `--steps` steps of the harness's no-op action (its
`LIBERO_DUMMY_ACTION`). Without `--cameras` the environment runs as scripts/robomemarena-eval runs
it, without camera observations; with it, the harness's two 256x256 cameras render every step.
Prints one line per task and a last line with the mean cost of a step; exits 1 if any task failed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback

import numpy as np

import fork

# The paper's 12 tasks (../shared/facts/robomemarena.md), by category.
PAPER_TASKS = {
    "transferring": [18, 25, 26],
    "counting": [6, 8, 9],
    "sequence": [2, 3],
    "occlusion": [20, 21, 23, 24],
}
NOOP = [0.0] * 6 + [-1.0]


def category(task: int) -> str:
    return next((c for c, ids in PAPER_TASKS.items() if task in ids), "other")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dir", required=True, help="the folder scripts/setup-robomemarena made")
    parser.add_argument("--tasks", default=",".join(str(t) for ids in PAPER_TASKS.values() for t in ids))
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument(
        "--cameras",
        nargs="?",
        const="256x256",
        help="render the two cameras, HEIGHTxWIDTH (256x256 when bare: the harness's constructor; its "
        "__main__ patches 480x640)",
    )
    args = parser.parse_args()
    arena = os.path.realpath(os.path.join(args.dir, "outside"))
    fork.prepare(args.dir, arena)
    from hymes_adapter import Detector  # after prepare: it imports the harness's policy_adapter
    _, _, bddl_dir = fork.paths(args.dir, arena)
    try:
        tasks = [int(t) for t in args.tasks.split(",") if t]
    except ValueError:
        print(f"smoke: --tasks {args.tasks!r} is not a comma-separated list of task numbers", file=sys.stderr)
        return 2
    if args.steps < 1:
        print("smoke: --steps must be at least 1", file=sys.stderr)
        return 2
    height = width = 256
    if args.cameras:
        from libero.libero.envs import OffScreenRenderEnv

        try:
            height, width = (int(v) for v in args.cameras.split("x"))
        except ValueError:
            print(f"smoke: --cameras {args.cameras!r} is not HEIGHTxWIDTH", file=sys.stderr)
            return 2
        mode = f"with two {height}x{width} cameras (agentview, eye in hand)"
    else:
        OffScreenRenderEnv = fork.without_cameras()
        mode = "without camera observations"
    print(f"smoke: {len(tasks)} RoboMemArena tasks, {args.steps} steps each, {mode}", flush=True)
    failed = []
    costs = []
    for task in tasks:
        try:
            bddl = fork.task_bddl(bddl_dir, task)
            # The fork samples its starting placements from numpy's global generator when it
            # builds an environment (and can fail to place them: RandomizationError), so seed it
            # first: the same placements on every run.
            np.random.seed(100)
            t0 = time.perf_counter()
            env = OffScreenRenderEnv(
                bddl_file_name=bddl,
                camera_heights=height,
                camera_widths=width,
                ignore_done=True,
                reward_shaping=True,
                control_freq=20,
                initialization_noise=None,
            )
            env.seed(100)
            obs = env.reset()
            built = time.perf_counter() - t0
            start = obs["robot0_eef_pos"].copy()
            t1 = time.perf_counter()
            for _ in range(args.steps):
                obs, _, _, _ = env.step(NOOP)
            stepped = time.perf_counter() - t1
            images = sorted(k for k in obs if k.endswith("_image"))
            if bool(args.cameras) != bool(images):
                raise AssertionError(f"camera observations {images} with --cameras {args.cameras}")
            objects = sorted(env.env.objects_dict)
            detector = Detector(env)
            t2 = time.perf_counter()
            for _ in range(5):
                sightings = detector.sightings()
            detect_ms = 1000.0 * (time.perf_counter() - t2) / 5
            in_view = sorted(n for n, (_, seen) in sightings.items() if seen)
            env.close()
            ms = 1000.0 * stepped / args.steps
            costs.append(ms)
            print(
                f"smoke: task {task} ({category(task)}, {os.path.basename(bddl)}): built in {built:.1f} s, "
                f"stepped {args.steps} in {stepped:.2f} s ({ms:.0f} ms a step, {1000.0 / ms:.0f} steps/s); "
                f"end effector at {start.round(3).tolist()}; objects {', '.join(objects)}; "
                f"the adapter's detector: {detect_ms:.1f} ms a request, in view {', '.join(in_view) or 'nothing'}",
                flush=True,
            )
        except Exception as exc:  # one task's failure is reported, the others still run
            traceback.print_exc()
            print(f"smoke: task {task} FAILED: {type(exc).__name__}: {exc}", flush=True)
            failed.append(task)
    if costs:
        mean = sum(costs) / len(costs)
        print(f"smoke: {len(costs)} of {len(tasks)} built and stepped, {mode}: {mean:.1f} ms a step on average ({1000.0 / mean:.0f} steps/s)")
    if failed:
        print(f"smoke: FAILED tasks {failed}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
