"""A checkpoint's normalisation, read from the preprocessor LeRobot saves next to it, agrees with
LeRobot's own normaliser: the state in, and the metadata's a = x std + mean out."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hymes_vla.models import STATE_KEY, _checkpoint_normalizers

MODES = ["MEAN_STD", "MIN_MAX", "QUANTILES", "QUANTILE10"]


@pytest.mark.parametrize("mode", MODES)
def test_checkpoint_statistics_match_lerobots_normaliser(tmp_path, mode):
    from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.processor import NormalizerProcessorStep, PolicyProcessorPipeline, UnnormalizerProcessorStep

    rng = np.random.default_rng(3)

    def stats(dim):
        lo = rng.uniform(-2, 0, dim)
        hi = lo + rng.uniform(0.5, 3, dim)
        out = {"mean": (lo + hi) / 2 + 0.1, "std": rng.uniform(0.2, 2, dim), "min": lo - 0.2, "max": hi + 0.2,
               "q01": lo, "q99": hi, "q10": lo + 0.1, "q90": hi - 0.1}
        return {k: torch.tensor(v, dtype=torch.float32) for k, v in out.items()}

    features = {STATE_KEY: PolicyFeature(FeatureType.STATE, (5,)), "action": PolicyFeature(FeatureType.ACTION, (4,))}
    norm_map = {FeatureType.STATE: NormalizationMode(mode), FeatureType.ACTION: NormalizationMode(mode)}
    all_stats = {STATE_KEY: stats(5), "action": stats(4)}
    step = NormalizerProcessorStep(features=features, norm_map=norm_map, stats=all_stats)
    PolicyProcessorPipeline(steps=[step], name="policy_preprocessor").save_pretrained(tmp_path)

    config = SimpleNamespace(normalization_mapping={"STATE": NormalizationMode.IDENTITY})
    state_norm, action_norm = _checkpoint_normalizers(str(tmp_path), config)
    assert (state_norm.mode, action_norm.mode) == (mode, mode)

    state = rng.uniform(-3, 3, (2, 5)).astype(np.float32)
    ours = state_norm.normalize(state)
    theirs = step._apply_transform(torch.from_numpy(state), STATE_KEY, FeatureType.STATE).numpy()
    assert np.abs(ours - theirs).max() <= 1e-5

    x = rng.uniform(-1.5, 1.5, (3, 4)).astype(np.float32)
    meta = action_norm.metadata(4)
    unnorm = UnnormalizerProcessorStep(features=features, norm_map=norm_map, stats=all_stats)
    actions = unnorm._apply_transform(torch.from_numpy(x), "action", FeatureType.ACTION, inverse=True).numpy()
    assert meta["mean"].dtype == np.float32 and meta["mean"].shape == (4,)
    assert np.abs(x * meta["std"] + meta["mean"] - actions).max() <= 1e-5


def test_no_saved_preprocessor_is_identity(tmp_path):
    config = SimpleNamespace(normalization_mapping={})
    state_norm, action_norm = _checkpoint_normalizers(str(tmp_path), config)
    state = np.arange(3, dtype=np.float32)
    assert (state_norm.normalize(state) == state).all()
    meta = action_norm.metadata(3)
    assert (meta["mean"] == 0).all() and (meta["std"] == 1).all()
