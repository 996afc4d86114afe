"""Run in .venv-lerobot (it imports lerobot): a synthetic LeRobot dataset for the crobo policy,
and a check of a policy lerobot-train saved. Driven by test_lerobot_policy.py; by hand:

    .venv-lerobot/bin/python tests/integrations/lerobot_synthetic.py write --root /tmp/ds
    .venv-lerobot/bin/lerobot-train --policy.type=crobo --dataset.root=/tmp/ds ...
    .venv-lerobot/bin/python tests/integrations/lerobot_synthetic.py check --root /tmp/ds \
        --policy OUT/checkpoints/last/pretrained_model

The task: a point at state s in [-1, 1]^2 moves toward a goal; the 64x64 camera shows it as a
disk at s on a dark background, and the action is the step toward the goal, 0.2 (g - s).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

REPO_ID = "crobo-test/point"
SIDE, FPS = 64, 10
GOAL = np.array([0.5, -0.25], dtype=np.float32)
FEATURES = {
    "observation.images.cam": {
        "dtype": "image",
        "shape": (SIDE, SIDE, 3),
        "names": ["height", "width", "channels"],
    },
    "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
    "action": {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]},
}


def render(state: np.ndarray) -> np.ndarray:
    """(2,) in [-1, 1] -> (SIDE, SIDE, 3) uint8: a yellow disk of radius 6 px at the state."""
    yy, xx = np.mgrid[0:SIDE, 0:SIDE]
    cx, cy = (state + 1) / 2 * (SIDE - 1)
    disk = (xx - cx) ** 2 + (yy - cy) ** 2 <= 36  # (SIDE, SIDE)
    img = np.full((SIDE, SIDE, 3), 20, dtype=np.uint8)
    img[disk] = (240, 220, 40)
    return img


def write(root: Path, episodes: int, frames: int, seed: int = 0, video: bool = False) -> dict:
    """LeRobotDataset.create + add_frame + save_episode + finalize; PNG frames, or with `video`
    the camera as LeRobot's video feature (its default codec, AV1, many episodes a file)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    features = FEATURES
    if video:
        cam = "observation.images.cam"
        features = {**FEATURES, cam: {**FEATURES[cam], "dtype": "video"}}
    ds = LeRobotDataset.create(REPO_ID, FPS, features, root=root, use_videos=video)
    for _ in range(episodes):
        s = rng.uniform(-1, 1, 2).astype(np.float32)
        for _ in range(frames):
            a = (0.2 * (GOAL - s)).astype(np.float32)
            ds.add_frame(
                {
                    "observation.images.cam": render(s),
                    "observation.state": s.copy(),
                    "action": a,
                    "task": "move the point to the goal",
                }
            )
            s = np.clip(s + a + rng.normal(0, 0.03, 2), -1, 1).astype(np.float32)
        ds.save_episode()
    ds.finalize()
    info = json.loads((root / "meta" / "info.json").read_text())
    return {
        "root": str(root),
        "episodes": ds.meta.total_episodes,
        "frames": ds.meta.total_frames,
        "version": info["codebase_version"],
        "codecs": sorted(
            f["info"]["video.codec"] for f in info["features"].values() if f["dtype"] == "video"
        ),
    }


def check(root: Path, policy_dir: Path, n: int = 8) -> dict:
    """Load the saved policy and its processors, select actions for n dataset frames."""
    from lerobot.configs import NormalizationMode
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.pretrained import PreTrainedPolicy
    from lerobot_policy_crobo import CroboPolicy  # registers the policy type

    policy = CroboPolicy.from_pretrained(policy_dir)
    assert isinstance(policy, PreTrainedPolicy)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    ds = LeRobotDataset(REPO_ID, root=root)
    items = [ds[i] for i in np.linspace(0, len(ds) - 1, n).astype(int)]
    batch = {k: torch.stack([it[k] for it in items]) for k in FEATURES}  # (n, ...) each
    target = batch.pop("action")  # (n, 2)
    policy.reset()
    with torch.no_grad():
        normed = pre(batch)
        action = post(policy.select_action(normed))  # (n, 2), in the dataset's units
        # crobo's uint8 (B, H, W, 3) frames give the same actions as LeRobot's float CHW
        cam = "observation.images.cam"
        hwc = (normed[cam] * 255).round().to(torch.uint8).permute(0, 2, 3, 1)  # (n, H, W, 3)
        uint8_diff = policy.select_action({**normed, cam: hwc}) - policy.select_action(normed)
    err = (action - target).abs().mean().item()
    try:  # images normalised by LeRobot and again by crobo: refused
        replace(policy.config, normalization_mapping={"VISUAL": NormalizationMode.MEAN_STD})
        refused = ""
    except ValueError as e:
        refused = str(e)
    # the same policy with mean-pooled patch tokens: the head's input keeps its width
    pooled = CroboPolicy(replace(policy.config, pooling="mean")).eval()
    with torch.no_grad():
        mean_inputs = pooled.inputs(pre(batch))  # (n, C*D + S)
    return {
        "action_shape": list(action.shape),
        "image_dtype": str(batch["observation.images.cam"].dtype),
        "image_range": [batch["observation.images.cam"].min().item(),
                        batch["observation.images.cam"].max().item()],
        "mean_abs_error": err,
        "mean_abs_action": target.abs().mean().item(),
        "config": {k: getattr(policy.config, k) for k in ("encoder", "pooling")},
        "visual_norm": policy.config.normalization_mapping["VISUAL"].value,
        "head_in_dim": policy.head[0].num_features,
        "mean_pool_inputs_shape": list(mean_inputs.shape),
        "uint8_max_abs_diff": uint8_diff.abs().max().item(),
        "visual_mean_std_refused": refused,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("write", "write-video", "check"))
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--policy", type=Path, help="check: a pretrained_model folder")
    args = p.parse_args(argv)
    if args.what.startswith("write"):
        out = write(args.root, args.episodes, args.frames, video=args.what == "write-video")
    else:
        out = check(args.root, args.policy)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
