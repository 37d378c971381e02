"""LeRobot 0.6.1's pi0, pi0.5 and SmolVLA, driven one Euler step at a time.

An adapter turns a protocol `prefix` (uint8 images, unnormalised state, a prompt or token ids) into
the model's prefix pass and key-value cache, computed once; `velocity` is then one `denoise_step` on
that cache, and `sample` is LeRobot's own `sample_actions` on the same inputs with the caller's
noise. Everything is in LeRobot's time convention (noise at t = 1); the server maps the other.

Builders: `build_tiny` (random weights, tiny configurations, offline: the tests), `build_full`
(full-size SmolVLA with random weights, offline: timing), `build_checkpoint` (a real checkpoint by
local path or hub id, with its normalisation statistics and its tokenizer).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from .protocol import BAD_REQUEST, ProtocolError

MODELS = ("pi0", "pi05", "smolvla")
STATE_KEY = "observation.state"
DEFAULT_CAMERA = "observation.images.base"
EMPTY_CAMERA = "observation.images.empty_camera_"

# The fallback tokenizer of models without one at hand offline: UTF-8 byte b -> id FALLBACK_OFFSET + b.
FALLBACK_OFFSET = 1000


@dataclass
class Camera:
    name: str
    height: int = 224
    width: int = 224


@dataclass
class Prefix:
    """What one `prefix` request computed: the model's inputs (for `sample`) and its cache."""

    batch: int
    images: list[torch.Tensor]
    img_masks: list[torch.Tensor]
    tokens: torch.Tensor
    token_mask: torch.Tensor
    state: torch.Tensor | None  # padded, normalised; None for pi0.5 (the state is in the tokens)
    pad_masks: torch.Tensor = None
    cache: Any = None


@dataclass
class Normalizer:
    """LeRobot's normalisation of one feature (NormalizationMode name + stats), numpy side."""

    mode: str = "IDENTITY"
    stats: dict[str, np.ndarray] = field(default_factory=dict)
    eps: float = 1e-8

    def _affine(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(centre, half-range) or (mean, std) such that x = (a - c) / s, or None for identity."""
        s = self.stats
        if self.mode == "MEAN_STD" and "mean" in s and "std" in s:
            return s["mean"], s["std"]
        pairs = {"MIN_MAX": ("min", "max"), "QUANTILES": ("q01", "q99"), "QUANTILE10": ("q10", "q90")}
        if self.mode in pairs and all(k in s for k in pairs[self.mode]):
            lo, hi = (s[k] for k in pairs[self.mode])
            return (hi + lo) / 2, (hi - lo) / 2
        return None

    def normalize(self, value: np.ndarray) -> np.ndarray:
        s = self.stats
        if self.mode == "MEAN_STD" and "mean" in s and "std" in s:
            return ((value - s["mean"]) / (s["std"] + self.eps)).astype(np.float32)
        pairs = {"MIN_MAX": ("min", "max"), "QUANTILES": ("q01", "q99"), "QUANTILE10": ("q10", "q90")}
        if self.mode in pairs and all(k in s for k in pairs[self.mode]):
            lo, hi = (s[k] for k in pairs[self.mode])
            denom = np.where(hi - lo == 0, np.float32(self.eps), hi - lo)
            return (2 * (value - lo) / denom - 1).astype(np.float32)
        return value.astype(np.float32)

    def metadata(self, dim: int) -> dict[str, np.ndarray]:
        """The protocol's {mean, std}: a = x std + mean."""
        affine = self._affine()
        if affine is None:
            return {"mean": np.zeros(dim, np.float32), "std": np.ones(dim, np.float32)}
        mean, std = affine
        return {"mean": np.asarray(mean, np.float32)[:dim], "std": np.asarray(std, np.float32)[:dim]}


class Tokenizer:
    """Prompts -> (ids [B, L] int64, mask [B, L] bool), as LeRobot's TokenizerProcessorStep calls
    the model's tokenizer; or, with `hf=None`, the documented fallback: the prompt's UTF-8 bytes b
    as ids FALLBACK_OFFSET + b, truncated to max_length, right-padded with id 0 (mask false)."""

    def __init__(self, max_length: int, padding: str, hf: Any = None):
        self.max_length = max_length
        self.padding = padding
        self.hf = hf

    @property
    def fallback(self) -> bool:
        return self.hf is None

    def __call__(self, prompts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        if self.hf is not None:
            out = self.hf(
                prompts,
                max_length=self.max_length,
                truncation=True,
                padding=self.padding,
                padding_side="right",
                return_tensors="pt",
            )
            return out["input_ids"].to(torch.long), out["attention_mask"].to(torch.bool)
        ids = np.zeros((len(prompts), self.max_length), np.int64)
        mask = np.zeros((len(prompts), self.max_length), bool)
        for row, prompt in enumerate(prompts):
            data = prompt.encode("utf-8")[: self.max_length]
            ids[row, : len(data)] = np.frombuffer(data, np.uint8).astype(np.int64) + FALLBACK_OFFSET
            mask[row, : len(data)] = True
        return torch.from_numpy(ids), torch.from_numpy(mask)


class Adapter:
    """One LeRobot flow-matching policy behind the protocol. Not thread-safe: the server holds one
    lock around every call (SmolVLA's velocity appends to the prefix's cache and crops it back)."""

    def __init__(
        self,
        kind: str,
        policy: Any,
        description: str,
        tokenizer: Tokenizer,
        state_norm: Normalizer,
        action_norm: Normalizer,
        device: str = "cpu",
    ):
        assert kind in MODELS
        self.kind = kind
        self.policy = policy.eval()
        self.model = policy.model
        self.config = policy.config
        self.description = description
        self.tokenizer = tokenizer
        self.state_norm = state_norm
        self.action_norm = action_norm
        self.device = torch.device(device)
        features = self.config.input_features
        # The cameras a client sends; LeRobot's `empty_cameras` placeholders it fills in itself
        # (a -1 image, masked out) when they are absent from the batch.
        self.cameras = [
            Camera(name, int(feat.shape[1]), int(feat.shape[2]))
            for name, feat in features.items()
            if name in self.config.image_features and not name.startswith(EMPTY_CAMERA)
        ]
        self.state_dim = int(features[STATE_KEY].shape[0]) if STATE_KEY in features else 0
        self.action_dim = int(self.config.output_features["action"].shape[0])
        self.chunk = int(self.config.chunk_size)
        self.padded_dim = int(self.config.max_action_dim)
        self.steps = int(self.config.num_steps if kind == "smolvla" else self.config.num_inference_steps)
        self.vocab = self._vocab_size()

    # -- metadata ------------------------------------------------------------------------------

    def metadata(self) -> dict[str, Any]:
        """The model's part of the metadata frame (the server adds protocol, time, limits)."""
        return {
            "model": self.description,
            "chunk": self.chunk,
            "action_dim": self.action_dim,
            "padded_dim": self.padded_dim,
            "steps": self.steps,
            "normalization": self.action_norm.metadata(self.action_dim),
            "images": [{"name": c.name, "height": c.height, "width": c.width} for c in self.cameras],
            "state_dim": self.state_dim,
            "prompt": "text",
        }

    def _vocab_size(self) -> int:
        if self.kind == "smolvla":
            return int(self.model.vlm_with_expert.config.text_config.vocab_size)
        return int(self.model.paligemma_with_expert.paligemma.config.text_config.vocab_size)

    # -- the prefix ----------------------------------------------------------------------------

    @torch.no_grad()
    def prefix(
        self,
        images: dict[str, np.ndarray],
        state: np.ndarray,
        prompt: list[str] | None = None,
        tokens: np.ndarray | None = None,
        token_mask: np.ndarray | None = None,
    ) -> Prefix:
        """images: name -> uint8 [B, H, W, 3] RGB; state: float32 [B, state_dim], unnormalised;
        either prompt (B str) or tokens/token_mask (int64/bool [B, L]). For pi0.5 the state goes
        into the prompt text (LeRobot's discretisation); given tokens must already carry it."""
        batch = state.shape[0]
        norm_state = self.state_norm.normalize(state)
        if tokens is None:
            assert prompt is not None
            ids, mask = self.tokenizer(self._prompts(prompt, norm_state))
        else:
            if tokens.size and (tokens.min() < 0 or tokens.max() >= self.vocab):
                raise ProtocolError(BAD_REQUEST, f"`tokens` must lie in [0, {self.vocab})")
            ids, mask = torch.from_numpy(tokens), torch.from_numpy(token_mask)
        ids, mask = ids.to(self.device), mask.to(self.device)
        lerobot_batch: dict[str, torch.Tensor] = {}
        for camera in self.cameras:
            # uint8 [B, H, W, 3] -> float [B, 3, H, W] in [0, 1], as a LeRobot dataset gives it.
            pixels = torch.from_numpy(images[camera.name]).to(self.device)
            lerobot_batch[camera.name] = pixels.permute(0, 3, 1, 2).to(torch.float32) / 255.0
        lerobot_batch[STATE_KEY] = torch.from_numpy(norm_state).to(self.device)
        if self.kind == "smolvla":
            imgs, img_masks = self.policy.prepare_images(lerobot_batch)
            padded_state = self.policy.prepare_state(lerobot_batch)
        else:
            imgs, img_masks = self.policy._preprocess_images(lerobot_batch)
            padded_state = self.policy.prepare_state(lerobot_batch) if self.kind == "pi0" else None
        handle = Prefix(batch, imgs, img_masks, ids, mask, padded_state)
        self._prefix_pass(handle)
        return handle

    def _prompts(self, prompts: list[str], norm_state: np.ndarray) -> list[str]:
        if self.kind != "pi05":
            # pi0's and SmolVLA's processors end the task with a newline before tokenising.
            return [p if p.endswith("\n") else p + "\n" for p in prompts]
        # pi0.5: LeRobot's own step writes the normalised state into the prompt.
        from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep
        from lerobot.lerobot_types import TransitionKey

        step = Pi05PrepareStateTokenizerProcessorStep(max_state_dim=self.config.max_state_dim)
        transition = {
            TransitionKey.OBSERVATION: {STATE_KEY: torch.from_numpy(norm_state)},
            TransitionKey.COMPLEMENTARY_DATA: {"task": list(prompts)},
        }
        return list(step(transition)[TransitionKey.COMPLEMENTARY_DATA]["task"])

    def _prefix_pass(self, h: Prefix) -> None:
        """The model's prefix forward with use_cache, exactly as its sample_actions does it."""
        if self.kind == "smolvla":
            from lerobot.policies.smolvla import modeling_smolvla as m

            embs, pad, att = self.model.embed_prefix(h.images, h.img_masks, h.tokens, h.token_mask, state=h.state)
            att_2d = m.make_att_2d_masks(pad, att)
            positions = torch.cumsum(pad, dim=1) - 1
            _, cache = self.model.vlm_with_expert.forward(
                attention_mask=att_2d,
                position_ids=positions,
                past_key_values=None,
                inputs_embeds=[embs, None],
                use_cache=self.config.use_cache,
            )
        else:
            if self.kind == "pi0":
                from lerobot.policies.pi0 import modeling_pi0 as m
            else:
                from lerobot.policies.pi05 import modeling_pi05 as m
            embs, pad, att = self.model.embed_prefix(h.images, h.img_masks, h.tokens, h.token_mask)
            att_4d = m.prepare_attention_masks_4d(m.make_att_2d_masks(pad, att))
            positions = torch.cumsum(pad, dim=1) - 1
            pwe = self.model.paligemma_with_expert
            pwe.paligemma.model.language_model.config._attn_implementation = "eager"
            _, cache = pwe.forward(
                attention_mask=att_4d,
                position_ids=positions,
                past_key_values=None,
                inputs_embeds=[embs, None],
                use_cache=True,
            )
        h.pad_masks = pad
        h.cache = cache

    # -- velocity and sample -------------------------------------------------------------------

    @torch.no_grad()
    def velocity(self, h: Prefix, x: np.ndarray, t: np.ndarray) -> np.ndarray:
        """One denoise_step: v(x_t, t) = the model's u, noise-at-one convention."""
        x_t = torch.from_numpy(x).to(self.device)
        time = torch.from_numpy(t).to(self.device)
        if self.kind == "pi0":
            v = self.model.denoise_step(h.state, h.pad_masks, h.cache, x_t, time)
        else:
            # pi0.5 clones the cache inside; SmolVLA appends to it and crops back to the prefix.
            v = self.model.denoise_step(h.pad_masks, h.cache, x_t, time)
        return v.to(torch.float32).cpu().numpy()

    @torch.no_grad()
    def sample(self, h: Prefix, noise: np.ndarray) -> np.ndarray:
        """LeRobot's own sample_actions on the prefix's inputs with this noise (padded, model space)."""
        eps = torch.from_numpy(noise).to(self.device)
        if self.kind == "pi05":
            out = self.model.sample_actions(h.images, h.img_masks, h.tokens, h.token_mask, noise=eps)
        else:
            out = self.model.sample_actions(h.images, h.img_masks, h.tokens, h.token_mask, h.state, noise=eps)
        return out.to(torch.float32).cpu().numpy()


# ---------------------------------------------------------------------------------------------
# Builders


def _features(cameras: list[Camera], state_dim: int, action_dim: int):
    from lerobot.configs import FeatureType, PolicyFeature

    inputs = {c.name: PolicyFeature(type=FeatureType.VISUAL, shape=(3, c.height, c.width)) for c in cameras}
    inputs[STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))
    outputs = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))}
    return inputs, outputs


@contextlib.contextmanager
def _patched(module: Any, name: str, value: Any):
    old = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, old)


@contextlib.contextmanager
def _tiny_paligemma(module: Any):
    """pi0/pi0.5 with openpi's "dummy" gemma (width 64, depth 4) for both towers and a one-layer
    SigLIP (LeRobot hard-codes the vision sizes, so its config is shrunk on the way in)."""
    tiny = module.GemmaConfig(width=64, depth=4, mlp_dim=128, num_heads=8, num_kv_heads=1, head_dim=16)
    real = module.PaliGemmaForConditionalGenerationWithPiGemma

    def paligemma(config):
        vision = config.vision_config
        vision.hidden_size = 32
        vision.intermediate_size = 64
        vision.num_hidden_layers = 1
        vision.num_attention_heads = 2
        vision.projection_dim = config.text_config.hidden_size
        return real(config=config)

    with _patched(module, "get_gemma_config", lambda variant: tiny), _patched(
        module, "PaliGemmaForConditionalGenerationWithPiGemma", paligemma
    ):
        yield


class _OfflineSmolVLMProcessor:
    """What SmolVLA reads from SmolVLM's processor (two image token ids), for configurations
    without the hub's processor files."""

    class tokenizer:  # noqa: N801 (mirrors processor.tokenizer)
        fake_image_token_id = 49189
        global_image_token_id = 49152

    @classmethod
    def from_pretrained(cls, *args, **kwargs):
        return cls()


# SmolVLM configurations (model_type smolvlm, llama text tower); "full" is SmolVLM2-500M's shape.
SMOLVLM_SIZES = {
    "tiny": {
        "text": dict(hidden_size=64, intermediate_size=128, num_hidden_layers=4, num_attention_heads=4,
                     num_key_value_heads=2, head_dim=16),
        "vision": dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2),
    },
    "full": {
        "text": dict(hidden_size=960, intermediate_size=2560, num_hidden_layers=32, num_attention_heads=15,
                     num_key_value_heads=5, head_dim=64, rope_theta=100000.0, rms_norm_eps=1e-5,
                     max_position_embeddings=8192),
        "vision": dict(hidden_size=768, intermediate_size=3072, num_hidden_layers=12, num_attention_heads=12),
    },
}


def _smolvlm_config_dir(size: str) -> str:
    from transformers import SmolVLMConfig

    sizes = SMOLVLM_SIZES[size]
    config = SmolVLMConfig(
        text_config=dict(model_type="llama", vocab_size=49280, **sizes["text"]),
        vision_config=dict(patch_size=16, image_size=512, **sizes["vision"]),
        scale_factor=4,
        image_token_id=49190,
    )
    # One folder per configuration, shared by every process that builds it; written whole, then
    # renamed into place, so a concurrent build never reads half a file.
    digest = hashlib.sha256(config.to_json_string().encode()).hexdigest()[:12]
    folder = os.path.join(tempfile.gettempdir(), f"hymes-vla-smolvlm-{size}-{digest}")
    if not os.path.isfile(os.path.join(folder, "config.json")):
        staging = tempfile.mkdtemp(prefix=f"hymes-vla-smolvlm-{size}-", dir=tempfile.gettempdir())
        config.save_pretrained(staging)
        try:
            os.rename(staging, folder)
        except OSError:  # another process got there first
            shutil.rmtree(staging, ignore_errors=True)
    return folder


def _smolvla_random(size: str, cameras, state_dim, action_dim, device):
    from lerobot.policies.smolvla import smolvlm_with_expert
    from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

    inputs, outputs = _features(cameras, state_dim, action_dim)
    config = SmolVLAConfig(
        device=device,
        vlm_model_name=_smolvlm_config_dir(size),
        load_vlm_weights=False,
        input_features=inputs,
        output_features=outputs,
    )
    with _patched(smolvlm_with_expert, "AutoProcessor", _OfflineSmolVLMProcessor):
        policy = SmolVLAPolicy(config)
    return policy


def _fallback_tokenizer(kind: str, config) -> Tokenizer:
    return Tokenizer(int(config.tokenizer_max_length), "max_length")


def build_tiny(
    kind: str,
    cameras: list[Camera] | None = None,
    state_dim: int = 6,
    action_dim: int = 6,
    seed: int = 0,
    device: str = "cpu",
) -> Adapter:
    """A tiny random-weight model, built offline from configuration (the tests' subject)."""
    cameras = cameras or [Camera(DEFAULT_CAMERA)]
    torch.manual_seed(seed)
    if kind == "smolvla":
        policy = _smolvla_random("tiny", cameras, state_dim, action_dim, device)
    else:
        inputs, outputs = _features(cameras, state_dim, action_dim)
        if kind == "pi0":
            from lerobot.policies.pi0 import modeling_pi0 as module
            from lerobot.policies.pi0.configuration_pi0 import PI0Config as Config

            policy_class = module.PI0Policy
        else:
            from lerobot.policies.pi05 import modeling_pi05 as module
            from lerobot.policies.pi05.configuration_pi05 import PI05Config as Config

            policy_class = module.PI05Policy
        with _tiny_paligemma(module):
            policy = policy_class(Config(device=device, input_features=inputs, output_features=outputs))
    name = {"pi0": "lerobot/pi0", "pi05": "lerobot/pi05", "smolvla": "lerobot/smolvla"}[kind]
    return Adapter(
        kind,
        policy,
        f"{name} (tiny, random weights, seed {seed}; fallback byte tokenizer)",
        _fallback_tokenizer(kind, policy.config),
        Normalizer(),
        Normalizer(),
        device,
    )


def build_full(
    kind: str,
    cameras: list[Camera] | None = None,
    state_dim: int = 6,
    action_dim: int = 6,
    seed: int = 0,
    device: str = "cpu",
) -> Adapter:
    """Full-size SmolVLA (smolvla_base's shape, about 450 M parameters) with random weights, from a
    configuration written offline: a timing subject, not a policy."""
    if kind != "smolvla":
        raise SystemExit("--full is only offered for smolvla (full-size pi0 is 4 B parameters)")
    cameras = cameras or [Camera(DEFAULT_CAMERA)]
    torch.manual_seed(seed)
    policy = _smolvla_random("full", cameras, state_dim, action_dim, device)
    return Adapter(
        kind,
        policy,
        f"lerobot/smolvla (full size, random weights, seed {seed}; fallback byte tokenizer)",
        _fallback_tokenizer(kind, policy.config),
        Normalizer(),
        Normalizer(),
        device,
    )


def _checkpoint_file(path_or_id: str, name: str) -> str | None:
    local = Path(path_or_id)
    if local.is_dir():
        candidate = local / name
        return str(candidate) if candidate.is_file() else None
    from huggingface_hub import hf_hub_download

    try:
        return hf_hub_download(path_or_id, name)
    except Exception:
        return None


def _checkpoint_normalizers(path_or_id: str, config) -> tuple[Normalizer, Normalizer]:
    """The state's and the action's normalisation from the checkpoint's saved preprocessor
    (policy_preprocessor.json's normalizer step and its safetensors), else identity."""
    modes = {str(getattr(k, "value", k)): str(getattr(v, "value", v)) for k, v in config.normalization_mapping.items()}
    state, action = Normalizer(modes.get("STATE", "IDENTITY")), Normalizer(modes.get("ACTION", "IDENTITY"))
    spec_file = _checkpoint_file(path_or_id, "policy_preprocessor.json")
    if spec_file is None:
        return Normalizer(), Normalizer()
    spec = json.loads(Path(spec_file).read_text())
    for step in spec.get("steps", []):
        if step.get("registry_name") != "normalizer_processor" or "state_file" not in step:
            continue
        norm_map = step.get("config", {}).get("norm_map", {})
        state.mode = str(norm_map.get("STATE", state.mode))
        action.mode = str(norm_map.get("ACTION", action.mode))
        state.eps = action.eps = float(step.get("config", {}).get("eps", 1e-8))
        tensors_file = _checkpoint_file(path_or_id, step["state_file"])
        if tensors_file is None:
            break
        from safetensors.numpy import load_file

        for key, value in load_file(tensors_file).items():
            feature, _, stat = key.rpartition(".")
            target = {STATE_KEY: state, "action": action}.get(feature)
            if target is not None:
                target.stats[stat] = value.astype(np.float32).reshape(-1)
        break
    return state, action


PALIGEMMA_TOKENIZER = "google/paligemma-3b-pt-224"  # what LeRobot's pi0 and pi0.5 processors load


def load_tokenizer(name: str):
    """The model's tokenizer, as LeRobot's TokenizerProcessorStep loads it (local cache or hub)."""
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(name)


def build_checkpoint(kind: str, path_or_id: str, device: str = "cpu") -> Adapter:
    """A real checkpoint (a folder LeRobot saved, or a hub id already in the local cache or
    reachable): its weights, its tokenizer, its normalisation statistics."""
    if kind == "pi0":
        from lerobot.policies.pi0.modeling_pi0 import PI0Policy as policy_class
    elif kind == "pi05":
        from lerobot.policies.pi05.modeling_pi05 import PI05Policy as policy_class
    else:
        from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy as policy_class
    policy = policy_class.from_pretrained(path_or_id)
    policy.to(device)
    config = policy.config
    if kind == "smolvla":
        hf = load_tokenizer(config.vlm_model_name)
        tokenizer = Tokenizer(int(config.tokenizer_max_length), config.pad_language_to, hf)
    else:
        hf = load_tokenizer(PALIGEMMA_TOKENIZER)
        tokenizer = Tokenizer(int(config.tokenizer_max_length), "max_length", hf)
    state_norm, action_norm = _checkpoint_normalizers(path_or_id, config)
    return Adapter(kind, policy, f"{path_or_id} ({kind}, checkpoint)", tokenizer, state_norm, action_norm, device)


Builder = Callable[..., Adapter]
