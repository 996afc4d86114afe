"""Frozen features for BC: computed once per demo frame and cached on disk.

The encoder is frozen and its transform deterministic, so encoding every frame once gives the
same training inputs as the reference harness, which re-encodes each minibatch.

    featurizer = load_featurizer("random:small")        # or a run dir, .pt, .safetensors, "state"
    feats = cached_features(featurizer, demo, cache_root)   # (T, D) float32

Cache layout: <cache_root>/<featurizer.cache_key>/<demo.key>.npy plus meta.json holding D.
Encoder specs: anything `crobo.load_encoder` takes; `py:package.module:function` calls a
function returning an encoder with the same contract (plug in an outside encoder without
code changes); `state` uses the expert's state observation instead of frames (the ceiling).
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demos import DemoRef, Episode


class ImageFeaturizer:
    """A frozen image encoder: (B, H, W, 3) uint8 -> (B, D) float32, in batches."""

    uses_frames = True

    def __init__(self, encoder: torch.nn.Module, spec: str, batch_size: int = 64) -> None:
        for attr in ("embed_dim", "cache_key"):
            if not hasattr(encoder, attr):
                raise ConfigError(
                    f"encoder '{spec}' has no '{attr}' attribute; see the encoder contract in "
                    "docs/DESIGN.md"
                )
        self.encoder = encoder.eval()
        self.spec = spec
        self.name = str(getattr(encoder, "name", spec))
        self.dim = int(encoder.embed_dim)
        self.cache_key = str(encoder.cache_key)
        self.batch_size = batch_size
        self.frames_encoded = 0  # frames through the encoder in this process (for benchmarks)

    @torch.no_grad()
    def encode(self, frames: np.ndarray) -> np.ndarray:
        """(T, H, W, 3) uint8 -> (T, D) float32."""
        out = []
        for start in range(0, len(frames), self.batch_size):
            chunk = frames[start : start + self.batch_size]
            feats = self.encoder(torch.from_numpy(np.ascontiguousarray(chunk)))  # (B, D)
            out.append(feats.float().cpu().numpy())
            self.frames_encoded += len(chunk)
        return np.concatenate(out)

    def episode(self, episode: Episode) -> np.ndarray:
        return self.encode(episode.frames)

    def step(self, frame: np.ndarray, state: np.ndarray | None) -> np.ndarray:
        """One online observation -> (D,)."""
        return self.encode(frame[None])[0]


class StateFeaturizer:
    """The expert's own state observation as the 'embedding' (BC ceiling, privileged)."""

    uses_frames = False

    def __init__(self, dim: int | None = None) -> None:
        self.spec = self.name = self.cache_key = "state"
        self.dim = dim
        self.frames_encoded = 0

    def episode(self, episode: Episode) -> np.ndarray:
        if episode.states is None:
            raise DataError(
                "these demonstrations hold no 'states'; the 'state' encoder needs demos recorded "
                "by crobo"
            )
        return episode.states.astype(np.float32)

    def step(self, frame: np.ndarray | None, state: np.ndarray) -> np.ndarray:
        return np.asarray(state, dtype=np.float32)


def load_featurizer(spec: str, batch_size: int = 64) -> ImageFeaturizer | StateFeaturizer:
    """Resolve an encoder spec (see the module docstring)."""
    if spec == "state":
        return StateFeaturizer()
    if spec.startswith("py:"):
        target = spec[3:]
        if ":" not in target:
            raise ConfigError(f"encoder spec '{spec}' should be py:package.module:function")
        module_name, func = target.rsplit(":", 1)
        try:
            factory = getattr(importlib.import_module(module_name), func)
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"cannot import encoder factory '{target}': {err}") from err
        return ImageFeaturizer(factory(), spec, batch_size)
    import crobo

    encoder = crobo.load_encoder(spec)
    print(f"encoder {spec}: evaluated at {encoder.resolution} px", file=sys.stderr)
    return ImageFeaturizer(encoder, spec, batch_size)


def cached_features(featurizer, demo: DemoRef, cache_root: Path | None) -> np.ndarray:
    """(T, D) features of one demo, from the cache when present, else computed and stored."""
    if cache_root is None or not featurizer.uses_frames:
        return featurizer.episode(demo.load())
    folder = Path(cache_root) / featurizer.cache_key
    path = folder / f"{demo.key}.npy"
    if path.is_file():
        try:
            feats = np.load(path)
        except (OSError, ValueError) as err:
            raise DataError(
                f"feature cache file {path} is unreadable ({err}); delete it to recompute"
            ) from err
        if feats.ndim != 2 or feats.shape[1] != featurizer.dim:
            raise DataError(
                f"feature cache {path} holds {feats.shape[-1]}-d features but encoder "
                f"'{featurizer.name}' gives {featurizer.dim}-d; its cache_key collides with "
                "another "
                f"encoder's. Use another --cache folder (the existing cache was left as it is)"
            )
        return feats
    folder.mkdir(parents=True, exist_ok=True)
    meta = folder / "meta.json"
    if meta.is_file():
        dim = json.loads(meta.read_text()).get("dim")
        if dim != featurizer.dim:
            raise DataError(
                f"feature cache {folder} was written for {dim}-d features, encoder "
                f"'{featurizer.name}' "
                f"gives {featurizer.dim}-d. Use another --cache folder (the cache was left as it "
                "is)"
            )
    else:
        meta.write_text(
            json.dumps({"encoder": featurizer.name, "spec": featurizer.spec, "dim": featurizer.dim})
        )
    feats = featurizer.episode(demo.load()).astype(np.float32)  # (T, D)
    tmp = path.with_name(path.stem + ".tmp.npy")
    np.save(tmp, feats)
    tmp.replace(path)
    return feats


def demo_features(featurizer, demos: list[DemoRef], cache_root: Path | None) -> list[np.ndarray]:
    """Features of every demo, with a progress bar over demos."""
    return [
        cached_features(featurizer, d, cache_root)
        for d in tqdm(demos, desc=f"features {featurizer.name}", unit="demo", leave=False)
    ]


def flare_fuse(feats: np.ndarray, history: int = 3) -> np.ndarray:
    """(T, D) embeddings -> (T, history * D) "flare" inputs.

    Row t is [e(t-h+2) - e(t-h+1), ..., e(t) - e(t-1), e(t)]; before the episode start the
    history repeats e(0), as the reference does at reset. For h = 3:
    [e(t-1) - e(t-2), e(t) - e(t-1), e(t)].
    """
    if history < 1:
        raise ConfigError(f"history must be >= 1, got {history}")
    T = len(feats)
    padded = np.concatenate([np.repeat(feats[:1], history - 1, axis=0), feats])  # (T + h - 1, D)
    window = np.stack(
        [padded[i : i + T] for i in range(history)], axis=1
    )  # (T, h, D), oldest first
    diffs = window[:, 1:] - window[:, :-1]  # (T, h - 1, D)
    return np.concatenate([diffs.reshape(T, -1), window[:, -1]], axis=1).astype(
        np.float32
    )  # (T, h * D)
