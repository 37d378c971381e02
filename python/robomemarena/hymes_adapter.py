"""A RoboMemArena policy adapter that asks `hymes serve` for each action chunk.

RoboMemArena's harness (`eval_tasks2_26.py --adapter-spec hymes_adapter.py:build_adapter
--adapter-kwargs '{"server": "ws://HOST:PORT"}'`) calls `reset()` before each episode and
`infer_actions(obs, prompt, resize_size)` whenever its plan of actions is empty; it executes up to
`--replan-steps` rows of what comes back. Each call is one request to `hymes serve` through PyPI's
`openpi-client` (`WebsocketClientPolicy`), in openpi's LIBERO schema:

| key | what |
|---|---|
| `observation/state` | float64 (8,): eef position (3), eef orientation as axis-angle (3), gripper finger qpos (2), as openpi's LIBERO runtime sends it |
| `prompt` | the harness's task prompt |
| `hymes/reset` | `True` on an episode's first request (the harness's trials share one prompt) |
| `hymes/keypoints` | the simulated detector's sightings (below), unless `keypoints="off"` |

The simulated detector. The paper grounds keypoints in camera images with SAM and DINOv2; here the
simulator gives what such a detector could honestly report: the position of each object of the
task (the BDDL's objects and fixtures but the table) from the fork's MuJoCo state, gated by what
the agentview and wrist cameras can see: line of sight from each camera to points of the object by
MuJoCo ray casts (visibility.py; no rendering, the run has no camera observations). Positions are
world coordinates, metres: the frame of `observation/state`'s end-effector position. Nothing else
is modelled here: the detector's bias, noise and misses and the last-seen memory of an object out
of view are `hymes serve`'s tracker's job. Formats (`keypoints=`):

- `"map"`: every object, `{"position": float64 (3,), "visible": bool}`; `visible: False` says the
  object is not in view at this step (the tracker keeps where it was last seen; an object never
  reported visible does not exist for the program);
- `"array"`: only the objects in view, each a float64 (3,) (the older format: no `visible` flag);
- `"off"`: no keypoints.

The adapter needs the environment the harness steps: `fork.without_cameras()` (called by
run_harness.py before the harness builds it) keeps it. Optional `log`: a JSON-lines file with one
line per request (episode, request, each object's position and whether it was in view, the
stage `hymes serve` answered with), for tests.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import time
from typing import Any
from urllib.parse import urlparse

import numpy as np
from openpi_client import websocket_client_policy
from policy_adapter import BasePolicyAdapter

import fork
import visibility

CAMERAS = ("agentview", "robot0_eye_in_hand")
FORMATS = ("map", "array", "off")


def quat_to_axis_angle(quat: np.ndarray) -> np.ndarray:
    """An (x, y, z, w) unit quaternion as axis * angle (robosuite's convention, as openpi sends it)."""
    x, y, z, w = (float(v) for v in quat)
    w = min(1.0, max(-1.0, w))
    s = math.sqrt(max(0.0, 1.0 - w * w))
    if s < 1e-9:
        return np.zeros(3)
    return np.array([x, y, z]) * (2.0 * math.acos(w) / s)


def libero_state(obs: dict[str, Any]) -> np.ndarray:
    """`observation/state` as openpi's LIBERO runtime builds it from robosuite's observation."""
    for key in ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"):
        if key not in obs:
            raise KeyError(f"the harness's observation has no {key!r} (keys: {sorted(obs)})")
    return np.concatenate(
        [
            np.asarray(obs["robot0_eef_pos"], dtype=np.float64),
            quat_to_axis_angle(np.asarray(obs["robot0_eef_quat"], dtype=np.float64)),
            np.asarray(obs["robot0_gripper_qpos"], dtype=np.float64),
        ]
    )


class Detector:
    """Object positions from the simulator, gated by the cameras' line of sight."""

    def __init__(self, env: Any, cameras: tuple[str, ...] = CAMERAS) -> None:
        self.env = env
        inner = env.env  # LIBERO's ControlEnv wraps the robosuite environment
        model, _ = visibility.raw(inner.sim)
        self.cameras = [mujoco_id(model, "camera", c) for c in cameras]
        heights, widths = inner.camera_heights, inner.camera_widths
        self.aspect = float(widths[0]) / float(heights[0])
        self.objects: dict[str, tuple[int, list[int]]] = {}
        named = {**inner.fixtures_dict, **inner.objects_dict}
        for name in sorted(named):
            if name.endswith("table") or name.endswith("_floor"):
                continue
            body = mujoco_id(model, "body", named[name].root_body)
            self.objects[name] = (body, visibility.subtree_geoms(model, body))

    def sightings(self) -> dict[str, tuple[np.ndarray, bool]]:
        model, data = visibility.raw(self.env.env.sim)
        out = {}
        for name, (body, geoms) in self.objects.items():
            seen = visibility.visible(model, data, self.cameras, geoms, self.aspect)
            out[name] = (np.array(data.xpos[body], dtype=np.float64), seen)
        return out


def mujoco_id(model: Any, kind: str, name: str) -> int:
    import mujoco

    i = mujoco.mj_name2id(model, getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}"), name)
    if i < 0:
        raise ValueError(f"the scene has no {kind} named {name!r}")
    return i


def wait_for(host: str, port: int, timeout_s: float) -> None:
    """Fails with the address when nothing listens there within `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=2.0):
                return
        except OSError as exc:
            if time.monotonic() > deadline:
                raise ConnectionError(f"no policy server at ws://{host}:{port} after {timeout_s:.0f} s: {exc}") from exc
            time.sleep(0.2)


def name_of(identity: Any) -> str:
    return str(identity.get("name", "?")) if isinstance(identity, dict) else str(identity)


class HymesAdapter(BasePolicyAdapter):
    def __init__(
        self,
        server: str = "ws://127.0.0.1:8000",
        keypoints: str = "map",
        api_key: str | None = None,
        log: str | None = None,
        connect_timeout_s: float = 30.0,
    ) -> None:
        if keypoints not in FORMATS:
            raise ValueError(f"keypoints={keypoints!r}: one of {', '.join(FORMATS)}")
        url = urlparse(server)
        if url.scheme != "ws" or not url.hostname or not url.port:
            raise ValueError(f"server={server!r}: want ws://HOST:PORT")
        wait_for(url.hostname, url.port, connect_timeout_s)
        self.client = websocket_client_policy.WebsocketClientPolicy(url.hostname, url.port, api_key=api_key)
        self.server = server
        self.format = keypoints
        self.log = open(log, "a", encoding="utf-8") if log else None
        self.detector: Detector | None = None
        self.episode = 0
        self.request = 0
        self.seen: dict[str, int] = {}
        metadata = self.client.get_server_metadata()
        logging.info(
            "hymes adapter: %s serves %s steered by %s (%s); keypoints %s: a simulated detector "
            "(simulator positions gated by ray-cast line of sight from %s)",
            server,
            name_of(metadata.get("policy")),
            name_of(metadata.get("program")),
            metadata.get("action_space", "?"),
            keypoints,
            " and ".join(CAMERAS),
        )
        if metadata.get("action_space") not in (None, "ee-delta"):
            raise ValueError(f"{server} serves a {metadata.get('action_space')} policy; LIBERO steps EE deltas (ee-delta)")

    def reset(self) -> None:
        self.summary()
        self.episode += 1
        self.request = 0
        self.seen = {}

    def summary(self) -> None:
        if self.request:
            seen = ", ".join(f"{n} {c}/{self.request}" for n, c in sorted(self.seen.items())) or "nothing"
            logging.info("hymes adapter: episode %d: %d requests; in view (requests): %s", self.episode, self.request, seen)

    def keypoints(self) -> dict[str, Any] | None:
        if self.format == "off":
            return None
        env = fork.current_env()
        if env is None:
            raise RuntimeError("no environment to read objects from: run the harness through run_harness.py")
        if self.detector is None or self.detector.env is not env:
            self.detector = Detector(env)
        sightings = self.detector.sightings()
        for name, (_, seen) in sightings.items():
            self.seen[name] = self.seen.get(name, 0) + int(seen)
        if self.format == "array":
            return {name: pos for name, (pos, seen) in sightings.items() if seen}
        return {name: {"position": pos, "visible": bool(seen)} for name, (pos, seen) in sightings.items()}

    def infer_actions(self, obs: dict[str, Any], prompt: str, resize_size: int) -> np.ndarray:
        request: dict[str, Any] = {"observation/state": libero_state(obs), "prompt": str(prompt)}
        if self.request == 0:
            request["hymes/reset"] = True
        keypoints = self.keypoints()
        if keypoints is not None:
            request["hymes/keypoints"] = keypoints
        self.request += 1
        reply = self.client.infer(request)
        actions = np.asarray(reply["actions"], dtype=np.float32)
        if actions.ndim != 2 or actions.shape[1] != 7:
            raise ValueError(f"{self.server} answered actions of shape {actions.shape}, not (chunk, 7) EE deltas")
        if self.log is not None:
            visible, positions = {}, {}
            for n, v in (keypoints or {}).items():
                visible[n] = v["visible"] if isinstance(v, dict) else True
                positions[n] = (v["position"] if isinstance(v, dict) else v).round(6).tolist()
            hymes = reply.get("hymes") or {}
            self.log.write(
                json.dumps(
                    {
                        "episode": self.episode,
                        "request": self.request,
                        "keypoints": self.format,
                        "visible": visible,
                        "position": positions,
                        "stage": hymes.get("stage_name"),
                        "rows": int(actions.shape[0]),
                    }
                )
                + "\n"
            )
            self.log.flush()
        return actions

    def close(self) -> None:
        self.summary()
        if self.log is not None:
            self.log.close()
            self.log = None


def build_adapter(**kwargs: Any) -> BasePolicyAdapter:
    return HymesAdapter(**kwargs)
