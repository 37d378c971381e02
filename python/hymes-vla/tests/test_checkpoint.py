"""The checkpoint path: a tiny SmolVLA saved the way LeRobot saves a trained policy (weights,
config, and a preprocessor with normalisation statistics) loads through build_checkpoint and
answers exactly as the model it was saved from, given the state it normalises."""

import numpy as np
import torch

from conftest import observation
from hymes_vla import models


def test_a_saved_checkpoint_serves_like_its_model(servers, tmp_path, monkeypatch):
    from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.policies.smolvla import smolvlm_with_expert
    from lerobot.processor import NormalizerProcessorStep, PolicyProcessorPipeline

    original = servers.adapter("smolvla")
    original.policy.save_pretrained(tmp_path)
    mean = torch.linspace(-1, 1, 6)
    std = torch.linspace(0.5, 2, 6)
    stats = {models.STATE_KEY: {"mean": mean, "std": std}, "action": {"mean": mean * 3, "std": std * 0.1}}
    features = {models.STATE_KEY: PolicyFeature(FeatureType.STATE, (6,)), "action": PolicyFeature(FeatureType.ACTION, (6,))}
    norm_map = {FeatureType.STATE: NormalizationMode.MEAN_STD, FeatureType.ACTION: NormalizationMode.MEAN_STD}
    step = NormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
    PolicyProcessorPipeline(steps=[step], name="policy_preprocessor").save_pretrained(tmp_path)

    # Offline there is no SmolVLM processor or tokenizer to load: the tiny model's stand-ins.
    monkeypatch.setattr(smolvlm_with_expert, "AutoProcessor", models._OfflineSmolVLMProcessor)
    monkeypatch.setattr(models, "load_tokenizer", lambda name: None)
    loaded = models.build_checkpoint("smolvla", str(tmp_path))

    meta = loaded.metadata()
    assert meta["images"] == original.metadata()["images"] and meta["state_dim"] == 6
    np.testing.assert_allclose(meta["normalization"]["mean"], (mean * 3).numpy(), rtol=1e-6)
    np.testing.assert_allclose(meta["normalization"]["std"], (std * 0.1).numpy(), rtol=1e-6)

    request = observation(meta, 2)
    raw_state = request["state"] * 2 + 0.5
    normalised = ((raw_state - mean.numpy()) / (std.numpy() + 1e-8)).astype(np.float32)
    x = np.random.default_rng(5).standard_normal((2, 50, 32)).astype(np.float32)
    t = np.full(2, 0.6, np.float32)
    v_loaded = loaded.velocity(loaded.prefix(request["images"], raw_state, prompt=request["prompt"]), x, t)
    v_original = original.velocity(original.prefix(request["images"], normalised, prompt=request["prompt"]), x, t)
    assert np.abs(v_loaded - v_original).max() <= 1e-5
