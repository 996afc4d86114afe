"""Hub folders in timm's layout, read: config.json, model.safetensors (and a model card
README.md), from `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]`.

    enc = crobo.load_encoder("hf-hub:ORG/crobo-demo")            # or "local-dir:out/crobo-demo"
    vit = timm.create_model("hf-hub:ORG/crobo-demo", pretrained=True)   # the same ViT in timm

config.json is the file timm's `load_model_config_from_path` / `_from_hf` read: `architecture`
is a registered timm VisionTransformer and `model_args` pin what makes it crobo's ViT (patch,
side, width, depth, heads, [CLS] with a position slot, token pooling, final norm, no head; timm's
defaults give the rest: qkv bias, LayerNorm eps 1e-6, exact GELU). This module finds the folder
and checks its config and weights; `crobo.encoders.hub_vit` builds the ViT from them and
`crobo.hub_export` writes such folders. crobo reads its own folders and timm's folders of plain
ViTs (global_pool 'token', a class token with a position slot, final norm; layer scale allowed);
a classifier head is dropped. `hf-hub:` goes through huggingface_hub's `snapshot_download`: its
cache (HF_HOME / HF_HUB_CACHE), token and HF_HUB_OFFLINE apply.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import torch

from crobo.errors import CheckpointError, CroboError
from crobo.models.vit import VIT_SIZES

HUB_PREFIXES = ("hf-hub:", "local-dir:")
CONFIG, WEIGHTS, CARD = "config.json", "model.safetensors", "README.md"
HEAD_KEYS = ("head.weight", "head.bias")  # timm's classifier; crobo's encoders have none
# model_args that would make timm build something other than crobo's ViT -> the value crobo's is
CROBO_ARGS = {
    "in_chans": 3,
    "class_token": True,
    "no_embed_class": False,
    "reg_tokens": 0,
    "pre_norm": False,
    "final_norm": True,
    "fc_norm": False,
    "qkv_bias": True,
    "qk_norm": False,
    "proj_bias": True,
    "pos_embed": "learn",
}
POOLS = ("token", "")  # the [CLS] after the final norm is the feature
# a registered plain timm ViT name, whose size and patch are timm's defaults for model_args
TIMM_VIT_NAME = re.compile(r"^vit_(tiny|small|base|large)_patch(\d+)_(\d+)$")
# model_args checked against the weights -> what in model.safetensors gives the value. A width,
# depth, MLP width or layer scale that differs is a load error in timm; a patch or side that
# differs is resampled by timm's checkpoint_filter_fn into another ViT than the file's, and the
# heads split the same weights into other attention maps: crobo refuses all of them.
WEIGHT_ARGS = {
    "embed_dim": "patch_embed.proj.weight's rows",
    "depth": "the blocks.N count",
    "num_heads": "the heads of crobo's ViT of that width",
    "mlp_ratio": "blocks.0.mlp.fc1.weight's rows / width",
    "patch_size": "patch_embed.proj.weight's kernel",
    "img_size": "pos_embed's grid x patch",
    "init_values": "ls1/ls2 gammas (layer scale) present",
}


def hub_folder(spec: str) -> Path:
    """The local folder of `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]` (downloaded or
    taken from huggingface_hub's cache)."""
    if spec.startswith("local-dir:"):
        folder = Path(spec[len("local-dir:") :]).expanduser()
        if not folder.is_dir():
            raise CheckpointError(
                f"encoder '{spec}': {folder} is not a folder; local-dir: takes a hub folder "
                f"({CONFIG} and {WEIGHTS}, e.g. from crobo export RUN --hub DIR)"
            )
        return folder
    repo_id, _, revision = spec[len("hf-hub:") :].partition("@")
    try:
        from huggingface_hub import constants, snapshot_download
        from huggingface_hub.utils import HfHubHTTPError, LocalEntryNotFoundError
    except ImportError:
        raise CroboError(
            f"encoder '{spec}': loading by hub id needs huggingface_hub (pip install 'crobo[hub]')"
        ) from None
    try:
        path = snapshot_download(
            repo_id, revision=revision or None, allow_patterns=[CONFIG, WEIGHTS]
        )
    except LocalEntryNotFoundError as err:
        cache = constants.HF_HUB_CACHE
        if constants.HF_HUB_OFFLINE:
            why = (
                "and HF_HUB_OFFLINE is set, so nothing is downloaded: fetch it once with the "
                "network on, or point HF_HOME / HF_HUB_CACHE at a cache that holds it"
            )
        else:
            why = f"and the Hub could not be reached ({str(err).splitlines()[0]})"
        raise CheckpointError(
            f"encoder '{spec}': {repo_id} is not in the Hugging Face cache {cache} {why}"
        ) from None
    except (HfHubHTTPError, ValueError) as err:  # not found, gated, a malformed id
        raise CheckpointError(
            f"encoder '{spec}': the Hub did not give {repo_id} ({str(err).splitlines()[0]})"
        ) from None
    return Path(path)


def read_hub_config(folder: Path, where: str) -> dict:
    """config.json of a hub folder, checked to describe a ViT crobo builds exactly."""
    path = folder / CONFIG
    if not path.is_file():
        raise CheckpointError(
            f"{where}: no {CONFIG} in {folder}; a hub folder in timm's layout holds {CONFIG} and "
            f"{WEIGHTS}"
        )
    try:
        cfg = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{where}: {path} is not valid JSON ({err})") from None
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{where}: {path} holds a {type(cfg).__name__}, not an object")
    pretrained = cfg.get("pretrained_cfg", {})
    arch = cfg.get("architecture", pretrained.get("architecture"))
    if not isinstance(arch, str) or not arch.startswith("vit_"):
        raise CheckpointError(
            f"{where}: {CONFIG} names the architecture {arch!r}; crobo loads timm's "
            "VisionTransformer only ('vit_...', e.g. vit_small_patch16_224)"
        )
    args = cfg.get("model_args", {})
    pool = args.get("global_pool", cfg.get("global_pool", "token"))
    if pool not in POOLS:
        raise CheckpointError(
            f"{where}: {arch} pools with global_pool={pool!r}; crobo's feature is the [CLS] after "
            "the final norm (global_pool 'token')"
        )
    differ = {k: args[k] for k, want in CROBO_ARGS.items() if k in args and args[k] != want}
    if args.get("fc_norm") is None:
        differ.pop("fc_norm", None)  # timm: None = off for token pooling
    if differ:
        raise CheckpointError(
            f"{where}: {CONFIG} model_args {differ} build a ViT that differs from crobo's "
            f"({', '.join(f'{k}={CROBO_ARGS[k]!r}' for k in differ)})"
        )
    return cfg


def read_hub_weights(spec: str) -> tuple[dict[str, torch.Tensor], dict, Path, list[str]]:
    """(state dict without a classifier head, config.json, folder, the head keys dropped) of
    `local-dir:PATH` or `hf-hub:ORG/NAME[@REVISION]`."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = hub_folder(spec)
    cfg = read_hub_config(folder, spec)
    weights = folder / WEIGHTS
    if not weights.is_file():
        others = sorted(p.name for p in (*folder.glob("*.bin"), *folder.glob("*.pth")))
        raise CheckpointError(
            f"{spec}: no {WEIGHTS} in {folder}" + (f" (crobo reads safetensors only, found "
            f"{', '.join(others)})" if others else "")
        )  # fmt: skip
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{weights} is not a readable safetensors file ({err})") from None
    ignored = [k for k in HEAD_KEYS if k in state]
    return {k: v for k, v in state.items() if k not in HEAD_KEYS}, cfg, folder, ignored


def check_model_args(cfg: dict, found: dict[str, object], where: str) -> None:
    """Refuse a config.json that describes another ViT than its model.safetensors holds.

    `found`: the values read from the weights' shapes, keyed as WEIGHT_ARGS (img_size None when
    the file has no position table; init_values a bool: layer scale on). A value is compared
    where model_args sets it, else where the architecture's name fixes it (vit_small_patch16_224:
    width, depth, heads and patch; not the side: timm resamples a table to its side, as crobo
    does, so a timm folder with a 384 px table under a _224 name loads in both)."""
    args = cfg.get("model_args", {})
    if not isinstance(args, dict):
        raise CheckpointError(f"{where}: {CONFIG} model_args is not an object")
    named: dict[str, object] = {}
    arch = str(cfg.get("architecture", ""))
    if match := TIMM_VIT_NAME.match(arch):
        width, depth, heads = VIT_SIZES[match.group(1)]
        named = {"embed_dim": width, "depth": depth, "num_heads": heads}
        named |= {"patch_size": int(match.group(2)), "mlp_ratio": 4.0, "init_values": None}
    wrong = []
    for key, how in WEIGHT_ARGS.items():
        said, by = (args[key], "model_args") if key in args else (named.get(key), arch)
        shown, got = said, found.get(key)
        if key == "init_values":  # timm: a gain to start from switches layer scale on
            said = bool(said) if key in args or match else None
        if isinstance(said, (list, tuple)) and len(set(said)) == 1:
            said = said[0]  # timm takes a side or a patch as (H, W) too
        if said is None or got is None:
            continue
        if key == "mlp_ratio" and isinstance(said, (int, float)) and abs(said - got) < 1e-6:
            continue
        if said != got:
            wrong.append(f"{key}={shown!r} ({by}) but {got!r} in {WEIGHTS} ({how})")
    if wrong:
        raise CheckpointError(
            f"{where}: {CONFIG} and {WEIGHTS} describe different ViTs: {'; '.join(wrong)}; timm "
            f"would fail on the folder or resample its weights into another model. Fix {CONFIG} "
            "or write the folder again (crobo export RUN --hub DIR)"
        )
