"""RoboMemArena's LIBERO fork, made importable the way its harness imports it, without editing it.

`scripts/setup-robomemarena` lays the fork's 32 files over LIBERO's package in a folder it owns
(`<dir>/libero_fork/libero`). Three things stand between that folder and the harness, and this
module does them before the harness runs:

- the fork's `libero/libero/__init__.py` is a one-line shim, so `from libero.libero import
  get_assets_path` (in LIBERO's object files) fails: `prepare` imports the fork's `libero` first
  (so the harness's own `sys.path.insert` of the outside `libero_fork`, which holds only the 32
  files, never decides what `libero` is) and copies its public names into `libero.libero`;
- the harness's `eval_tasks2_26.py` takes the truth value of a camera image (its line 558,
  `obs.get("agentview_image") or ...`) and raises at the first policy step with cameras on:
  `without_cameras` makes every `OffScreenRenderEnv` built afterwards run with
  `use_camera_obs=False` (the harness's stage monitors and goal check read simulator state, so its
  scores stand; there are no images, hence no videos);
- a policy adapter gets only the observation dict, not the simulator: `without_cameras` also keeps
  the last environment built (`current_env()`), so the adapter can read object poses and cast rays
  in the same MuJoCo model the harness steps.
"""

from __future__ import annotations

import os
import sys
from typing import Any

PROTOCOL = (
    "no camera observations (use_camera_obs=False: eval_tasks2_26.py line 558 cannot take image "
    "arrays), hence no videos; stage monitors and the BDDL goal read simulator state"
)

_ENVS: list[Any] = []


def paths(folder: str, arena: str) -> tuple[str, str, str]:
    """The laid fork's root, the harness's scripts folder and its bddl folder."""
    bench = os.path.join(arena, "evaluation_benchmark")
    return (
        os.path.join(folder, "libero_fork"),
        os.path.join(bench, "scripts"),
        os.path.join(bench, "bddl"),
    )


def prepare(folder: str, arena: str) -> None:
    """Puts the laid fork (`folder`: what scripts/setup-robomemarena printed) and the harness's
    scripts on `sys.path` and fills `libero.libero`."""
    fork_root, scripts, _ = paths(folder, arena)
    for p in (scripts, fork_root):
        if not os.path.isdir(p):
            raise FileNotFoundError(f"{p} is not a folder (run scripts/setup-robomemarena)")
        if p in sys.path:
            sys.path.remove(p)
        sys.path.insert(0, p)
    import libero  # the fork's top package: LIBERO's libero/libero

    if not os.path.abspath(libero.__file__).startswith(os.path.abspath(fork_root)):
        raise ImportError(f"`libero` came from {libero.__file__}, not the laid fork under {fork_root}")
    import libero.libero as shim

    for name in dir_public(libero):
        if not hasattr(shim, name):
            setattr(shim, name, getattr(libero, name))


def dir_public(module: Any) -> list[str]:
    return [n for n in vars(module) if not n.startswith("_")]


def without_cameras() -> type:
    """Makes `OffScreenRenderEnv` run without camera observations and remember what it built."""
    from libero.libero.envs import OffScreenRenderEnv

    if getattr(OffScreenRenderEnv, "_hymes_without_cameras", False):
        return OffScreenRenderEnv
    original = OffScreenRenderEnv.__init__

    def init(self, *args: Any, **kwargs: Any) -> None:
        kwargs["use_camera_obs"] = False
        original(self, *args, **kwargs)
        _ENVS.append(self)

    OffScreenRenderEnv.__init__ = init
    OffScreenRenderEnv._hymes_without_cameras = True
    return OffScreenRenderEnv


def current_env() -> Any | None:
    """The last environment built since `without_cameras`, or None."""
    return _ENVS[-1] if _ENVS else None


def task_bddl(bddl_dir: str, task_id: int) -> str:
    """The BDDL file of RoboMemArena task `task_id`, or a ValueError naming what there is."""
    import glob

    found = sorted(glob.glob(os.path.join(bddl_dir, f"{task_id}_*.bddl")))
    if not found:
        have = sorted(
            int(os.path.basename(p).split("_", 1)[0])
            for p in glob.glob(os.path.join(bddl_dir, "*_*.bddl"))
            if os.path.basename(p).split("_", 1)[0].isdigit()
        )
        raise ValueError(f"no RoboMemArena task {task_id} in {bddl_dir} (it has tasks {have[0]}..{have[-1]})" if have else f"no BDDL files in {bddl_dir}")
    return found[0]
