"""crobo's own rollout of a policy that `lerobot-train --policy.type=crobo` saved, on the seeds
`lerobot-eval --seed S` gives its episodes (S, S + 1, ...), to set beside lerobot-eval's score.

The episodes run in `KitchenSuite.run_episode` / `DMCSuite.run_episode`, the code `crobo eval bc`
rolls out with; the LeRobot policy is called through crobo's featurizer and policy contracts
(its encoder on the frame, its head, its saved action unnormaliser). Needs lerobot and the
`lerobot_policy_crobo` plugin (run in .venv-lerobot).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch


class LeRobotImageFeaturizer:
    """crobo's featurizer contract (`step(frame, state) -> (D,)`) on a LeRobot crobo policy's
    encoder, the frame turned into a tensor by LeRobot's own preprocess_observation (uint8 HWC
    -> float CHW / 255), as lerobot-eval does."""

    uses_frames = True

    def __init__(self, policy) -> None:
        if len(policy.camera_keys) != 1:
            raise ValueError(
                f"crobo's rollouts use one camera; the policy has {policy.camera_keys}"
            )
        self.policy, self.key = policy, policy.camera_keys[0]

    @torch.no_grad()
    def step(self, frame: np.ndarray, state) -> np.ndarray:
        from lerobot.envs.utils import preprocess_observation

        pixels = frame[None]  # (1, H, W, 3) uint8
        if self.key.startswith("observation.images."):
            pixels = {self.key.removeprefix("observation.images."): pixels}
        image = preprocess_observation({"pixels": pixels})[self.key]  # (1, 3, H, W)
        return self.policy.image_features(image)[0].numpy()  # (D,)


class HeadThenUnnormalize(torch.nn.Module):
    """crobo's policy contract (`(1, I) -> (1, A)`): the LeRobot policy's head, then its saved
    postprocessor (MEAN_STD unnormalisation of the action)."""

    def __init__(self, policy, post) -> None:
        super().__init__()
        self.policy, self.post = policy, post

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.post(self.policy.head(x))


@contextlib.contextmanager
def kitchen_envs_made() -> Iterator[list]:
    """The kitchen envs `KitchenSuite.run_episode` makes while inside, to read their
    solved-step counts afterwards (run_episode returns only the success)."""
    import crobo.envs.kitchen as crobo_kitchen

    made, crobo_make = [], crobo_kitchen.make

    def spy(*args, **kwargs):
        made.append(crobo_make(*args, **kwargs))
        return made[-1]

    crobo_kitchen.make = spy
    try:
        yield made
    finally:
        crobo_kitchen.make = crobo_make


def load(policy_dir: Path) -> tuple[LeRobotImageFeaturizer, HeadThenUnnormalize]:
    """A saved pretrained_model folder as crobo's featurizer and policy."""
    import lerobot_policy_crobo  # noqa: F401  registers the policy type
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot_policy_crobo import CroboPolicy

    policy = CroboPolicy.from_pretrained(policy_dir).eval()
    _, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    return LeRobotImageFeaturizer(policy), HeadThenUnnormalize(policy, post)


def episode(
    suite: str, task: str, size: int, seed: int, featurizer, head
) -> dict[str, float | bool | int]:
    """One episode from `seed`: kitchen {"success", "solved_steps"}, DMC {"return"}."""
    from crobo.evaluation.bc.dmc import DMCSuite
    from crobo.evaluation.bc.kitchen import KitchenSuite

    if suite == "dmc":
        # the LeRobot policy sees one frame: no flare history
        settings = {"size": size, "action_repeat": 2, "max_steps": None}
        return {"return": DMCSuite(history=1).run_episode(task, seed, featurizer, head, settings)}
    camera = featurizer.key.removeprefix("observation.images.")
    with kitchen_envs_made() as made:
        score = KitchenSuite().run_episode(
            task, seed, featurizer, head, {"camera": camera, "size": size}
        )
    return {"success": score == 100.0, "solved_steps": int(made[-1].solved_steps)}


def rollout(
    suite: str,
    task: str,
    size: int,
    policy_dir: Path,
    seeds: list[int],
    done: list[dict] | None = None,
    after_each: Callable[[list[dict]], None] | None = None,
) -> list[dict]:
    """crobo's rollouts of a LeRobot crobo policy on `seeds`, one dict per episode with its seed;
    `done` (episodes already rolled out, in order) are kept and `after_each` sees the list after
    every new episode, so a caller can save it and resume."""
    episodes = list(done or [])
    if [e["seed"] for e in episodes] != seeds[: len(episodes)]:
        raise ValueError(f"the saved episodes' seeds are not the first of {seeds}")
    featurizer, head = load(policy_dir)
    for seed in seeds[len(episodes) :]:
        episodes.append({"seed": seed, **episode(suite, task, size, seed, featurizer, head)})
        if after_each is not None:
            after_each(episodes)
    return episodes
