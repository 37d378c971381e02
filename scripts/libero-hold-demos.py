"""Writes the demonstrations of the `libero-hold` policy (host/serve/assets/libero-hold): an arm
that keeps still in LIBERO's end-effector-delta space, with small random drifts. Not a skill: a
policy with no task knowledge, so that what moves the arm under `hymes serve` is the program's
constraint (the serve tests steer it through LIBERO).

Observation (8): LIBERO's state, eef position (3), axis-angle (3), finger qpos (2), drawn over
the Panda's table-top workspace. Action (7): xyz deltas drawn independently each step with a
standard deviation of 0.3 action units (about the spread of LIBERO's own demonstrations, so
guidance meets a policy of a realistic action scale; on average the arm stays where it is),
small rotation deltas, gripper -1 (open).

    python3 scripts/libero-hold-demos.py OUT_DIR [EPISODES] [STEPS] [SEED]
"""

import json
import math
import os
import random
import sys


def main() -> None:
    out = sys.argv[1]
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 400
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 30
    rng = random.Random(int(sys.argv[4]) if len(sys.argv) > 4 else 0)
    demos = []
    for _ in range(episodes):
        pos = [rng.uniform(-0.25, 0.15), rng.uniform(-0.3, 0.3), rng.uniform(0.9, 1.35)]
        rot = [math.pi + rng.gauss(0, 0.2), rng.gauss(0, 0.2), rng.gauss(0, 0.2)]
        finger = rng.uniform(0.02, 0.04)
        observations, actions = [], []
        for _ in range(steps):
            observations.append(pos + rot + [finger, -finger])
            delta = [rng.gauss(0, 0.3) for _ in range(3)]
            turn = [rng.gauss(0, 0.01) for _ in range(3)]
            actions.append(delta + turn + [-1.0])
            pos = [p + 0.01 * d for p, d in zip(pos, delta)]
        demos.append({"observations": observations, "actions": actions})
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "demos.json"), "w") as f:
        json.dump(
            {
                "format": "hymes-demos/1",
                "action_space": "ee-delta",
                "action_dim": 7,
                "observation_dim": 8,
                "delta_scale_m": 0.01,
                "gripper": {"index": 6, "closed": 1.0, "open": -1.0},
                "episodes": demos,
            },
            f,
        )


if __name__ == "__main__":
    main()
