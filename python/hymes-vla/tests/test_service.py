"""What does not need a real model: `internal` errors, and the command line's first line."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import Client
from hymes_vla import protocol as p
from hymes_vla.models import Camera
from hymes_vla.server import VelocityService, serve_in_background


class BrokenAdapter:
    """Answers the prefix, then raises in the model."""

    description = "broken"
    cameras = [Camera("observation.images.base", 8, 8)]
    state_dim, action_dim, chunk, padded_dim, steps = 2, 2, 4, 3, 10

    def metadata(self):
        return {"model": self.description, "chunk": self.chunk, "action_dim": 2, "padded_dim": 3,
                "steps": 10, "normalization": {"mean": np.zeros(2, np.float32), "std": np.ones(2, np.float32)},
                "images": [{"name": "observation.images.base", "height": 8, "width": 8}],
                "state_dim": 2, "prompt": "text"}

    def prefix(self, images, state, prompt=None, tokens=None, token_mask=None):
        class Handle:
            batch = state.shape[0]

        return Handle()

    def velocity(self, handle, x, t):
        raise RuntimeError("the model fell over")

    sample = velocity


def test_a_model_that_raises_is_internal_and_the_connection_stays():
    server, port = serve_in_background(VelocityService(BrokenAdapter()))
    try:
        client = Client(f"ws://127.0.0.1:{port}")
        prefix = client.request({"type": "prefix", "images": {"observation.images.base": np.zeros((1, 8, 8, 3), np.uint8)},
                                 "state": np.zeros((1, 2), np.float32), "prompt": ["x"]})
        assert prefix["type"] == "prefix"
        for _ in range(2):
            reply = client.request({"type": "velocity", "prefix": prefix["prefix"],
                                    "x": np.zeros((1, 4, 3), np.float32), "t": np.ones(1, np.float32)})
            assert reply["type"] == "error" and reply["code"] == "internal" and reply["seq"] == client.seq
            assert "the model fell over" in reply["message"]
        client.close()
    finally:
        server.shutdown()


def test_command_line_prints_its_address_first():
    from websockets.exceptions import ConnectionClosed

    env = dict(os.environ, HF_HUB_OFFLINE="1", PYTHONPATH=str(Path(__file__).parents[1] / "src"))
    child = subprocess.Popen(
        [sys.executable, "-m", "hymes_vla", "--model", "smolvla", "--tiny", "--port", "0",
         "--time", "noise-at-zero", "--action-dim", "4", "--state-dim", "5",
         "--camera", "observation.images.top:96x128", "--camera", "observation.images.wrist",
         "--fault", "exit", "--fault-after", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, text=True,
    )
    try:
        line = child.stdout.readline().strip()
        assert line.startswith("listening on ws://127.0.0.1:"), line
        client = Client(line.removeprefix("listening on "))
        meta = client.metadata
        assert meta["time"] == "noise-at-zero" and meta["action_dim"] == 4 and meta["state_dim"] == 5
        assert meta["images"] == [{"name": "observation.images.top", "height": 96, "width": 128},
                                  {"name": "observation.images.wrist", "height": 224, "width": 224}]
        request = {"type": "prefix", "state": np.zeros((1, 5), np.float32), "prompt": ["go"],
                   "images": {c["name"]: np.zeros((1, c["height"], c["width"], 3), np.uint8) for c in meta["images"]}}
        reply = client.request(request)
        assert reply["type"] == "prefix", reply
        v = client.request({"type": "velocity", "prefix": reply["prefix"], "x": np.zeros((1, 50, 32), np.float32),
                            "t": np.zeros(1, np.float32)})
        assert v["type"] == "velocity" and v["v"].shape == (1, 50, 32)
        # --fault exit: the second velocity call ends the process, as a killed server would.
        with pytest.raises(ConnectionClosed):
            client.request({"type": "velocity", "prefix": reply["prefix"], "x": np.zeros((1, 50, 32), np.float32),
                            "t": np.zeros(1, np.float32)})
        assert child.wait(timeout=30) == 3
    finally:
        child.kill()
        child.wait()


def fault_server(kind=None, after=1, delay_s=0.0):
    from hymes_vla.server import Faults

    class Echo(BrokenAdapter):
        def velocity(self, handle, x, t):
            return x + 1

    return serve_in_background(VelocityService(Echo(), faults=Faults(kind, after, delay_s)))


def start_episode(port):
    client = Client(f"ws://127.0.0.1:{port}")
    prefix = client.request({"type": "prefix", "images": {"observation.images.base": np.zeros((1, 8, 8, 3), np.uint8)},
                             "state": np.zeros((1, 2), np.float32), "prompt": ["x"]})["prefix"]
    x = np.zeros((1, 4, 3), np.float32)
    good = client.request({"type": "velocity", "prefix": prefix, "x": x, "t": np.ones(1, np.float32)})
    assert good["type"] == "velocity" and (good["v"] == 1).all()
    return client, prefix, x


@pytest.mark.parametrize("kind", ["malformed", "wrong-shape", "wrong-seq", "non-finite", "close"])
def test_faults_for_testing_clients(kind):
    from websockets.exceptions import ConnectionClosed

    server, port = fault_server(kind)
    try:
        client, prefix, x = start_episode(port)
        request = {"type": "velocity", "prefix": prefix, "x": x, "t": np.ones(1, np.float32)}
        if kind == "close":
            with pytest.raises(ConnectionClosed):
                client.request(request)
            return
        if kind == "malformed":
            with pytest.raises(p.ProtocolError):
                client.request(request)
            return
        reply = client.request(request)
        if kind == "wrong-shape":
            assert reply["v"].shape == (1, 4, 2)
        elif kind == "wrong-seq":
            assert reply["seq"] == client.seq + 1
        else:
            assert np.isnan(reply["v"]).any()
        client.close()
    finally:
        server.shutdown()


def test_delayed_replies():
    import time

    server, port = fault_server(delay_s=0.2)
    try:
        client, prefix, x = start_episode(port)
        started = time.perf_counter()
        client.request({"type": "velocity", "prefix": prefix, "x": x, "t": np.ones(1, np.float32)})
        assert time.perf_counter() - started >= 0.2
        client.close()
    finally:
        server.shutdown()


def test_the_ee_delta_convention_is_in_the_metadata_only_when_given():
    from hymes_vla.server import Gripper

    plain = VelocityService(BrokenAdapter()).metadata()
    assert "delta_scale_m" not in plain and "gripper" not in plain
    meta = VelocityService(BrokenAdapter(), action_space="ee-delta", delta_scale_m=0.01,
                           gripper=Gripper.parse("1:1:-1")).metadata()
    assert meta["action_space"] == "ee-delta" and meta["delta_scale_m"] == 0.01
    assert meta["gripper"] == {"index": 1, "closed": 1.0, "open": -1.0}
    # It goes over the wire as the Rust client reads it.
    assert p.unpack(p.pack(meta))["gripper"] == {"index": 1, "closed": 1.0, "open": -1.0}


@pytest.mark.parametrize("delta, gripper, says", [
    (0.0, None, "delta_scale_m 0.0"),
    (float("nan"), None, "delta_scale_m nan"),
    (2.0, None, "in (0, 1]"),
    (None, "2:1:-1", "gripper index 2 is outside the 2 action columns"),
    (None, "1:1:1", "must be finite and differ"),
    (None, "1:inf:-1", "must be finite and differ"),
])
def test_a_bad_convention_is_refused_naming_it(delta, gripper, says):
    from hymes_vla.server import Gripper

    with pytest.raises(ValueError, match=re.escape(says)):
        VelocityService(BrokenAdapter(), delta_scale_m=delta,
                        gripper=Gripper.parse(gripper) if gripper else None)


@pytest.mark.parametrize("text", ["6:1", "six:1:-1", "6:1:-1:0", ""])
def test_a_malformed_gripper_is_refused(text):
    from hymes_vla.server import Gripper

    with pytest.raises(ValueError, match="expected INDEX:CLOSED:OPEN"):
        Gripper.parse(text)


def test_libero_preset_sends_lerobots_libero_shapes_and_convention():
    env = dict(os.environ, HF_HUB_OFFLINE="1", PYTHONPATH=str(Path(__file__).parents[1] / "src"))
    child = subprocess.Popen(
        [sys.executable, "-m", "hymes_vla", "--model", "smolvla", "--tiny", "--port", "0", "--libero"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, text=True,
    )
    try:
        line = child.stdout.readline().strip()
        assert line.startswith("listening on ws://127.0.0.1:"), line
        client = Client(line.removeprefix("listening on "))
        meta = client.metadata
        assert meta["action_space"] == "ee-delta" and meta["action_dim"] == 7 and meta["state_dim"] == 8
        assert [c["name"] for c in meta["images"]] == ["observation.images.image", "observation.images.image2"]
        assert meta["delta_scale_m"] == 0.01
        assert meta["gripper"] == {"index": 6, "closed": 1.0, "open": -1.0}
        client.close()
    finally:
        child.kill()
        child.wait()
