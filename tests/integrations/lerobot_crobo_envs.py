"""Run in .venv-lerobot (it imports lerobot and the env plugin): checks of the env plugin
plugins/lerobot_env_crobo through LeRobot's own config parsing and make_env, a small dataset
recorded in a plugin env for lerobot-train, and crobo's own rollout of a policy lerobot-train
saved, to set beside lerobot-eval's. Driven by test_lerobot_env.py; by hand:

    .venv-lerobot/bin/python tests/integrations/lerobot_crobo_envs.py envs
    .venv-lerobot/bin/python tests/integrations/lerobot_crobo_envs.py write --env dmc \
        --task reacher/easy --root /tmp/ds --size 64
    .venv-lerobot/bin/python tests/integrations/lerobot_crobo_envs.py rollout --env dmc \
        --task reacher/easy --size 64 --policy OUT/checkpoints/last/pretrained_model \
        --seed 1000 --episodes 2

Each prints one JSON line last.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import make_dataclass
from pathlib import Path

import numpy as np
import torch

REPO_ID = "crobo-test/env"


def env_config(env: str, task: str, size: int, camera: str = "left_cap2"):
    """The plugin's config through LeRobot's registry (what --env.type=... resolves to)."""
    import lerobot_env_crobo  # noqa: F401  registers the types, as lerobot's plugin discovery does
    from lerobot.envs.factory import make_env_config

    if env == "kitchen":
        return make_env_config("crobo_kitchen", task=task, camera=camera, image_size=size)
    return make_env_config("crobo_dmc", task=task, image_size=size)


def refusal(build) -> str:
    try:
        build()
    except (ValueError, ModuleNotFoundError) as err:
        return str(err)
    return ""


def check_envs() -> dict:
    """Parse both types as lerobot-eval does, make 2-env vector envs with LeRobot's make_env,
    and compare their seeded first observation with crobo's own env seeded alike."""
    import draccus
    import lerobot_env_crobo  # noqa: F401
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    from crobo.envs.dmc import DMCEnv
    from crobo.envs.kitchen import make

    # the `env` field of lerobot-eval's EvalPipelineConfig, alone (a real type, not a string)
    Pipeline = make_dataclass("Pipeline", [("env", EnvConfig)])

    def parse(*args: str) -> EnvConfig:
        return draccus.parse(config_class=Pipeline, args=list(args)).env

    out: dict = {"registered": sorted(EnvConfig.get_known_choices())}
    parsed = parse(
        "--env.type=crobo_kitchen", "--env.task=ldoor_open", "--env.camera=left_cap2,right_cap2"
    )
    out["parsed_kitchen"] = [type(parsed).__name__, parsed.task, list(parsed.cameras)]
    parsed = parse("--env.type=crobo_dmc", "--env.task=walker/walk")
    out["parsed_dmc"] = [type(parsed).__name__, parsed.task, parsed.gym_kwargs["max_episode_steps"]]
    for env, task, seeds in (("kitchen", "sdoor_open", [7, 8]), ("dmc", "reacher/easy", [3, 4])):
        cfg = env_config(env, task, 32, camera="left_cap2,right_cap2")
        # DMC in worker processes (forkserver, as lerobot-eval's default): they find the
        # gymnasium id by importing the plugin again
        vec = make_env(cfg, n_envs=2, use_async_envs=env == "dmc")[cfg.type][0]
        obs, info = vec.reset(seed=seeds)
        lerobot_obs = preprocess_observation(obs)
        step_obs, reward, terminated, truncated, step_info = vec.step(
            np.zeros((2, *vec.single_action_space.shape), np.float32)
        )
        if env == "kitchen":
            with make(task, camera="right_cap2", size=32) as sim:
                proprio = sim.reset(seed=seeds[1])
                same_start = bool(
                    np.array_equal(obs["agent_pos"][1], proprio)
                    and np.array_equal(obs["pixels"]["right_cap2"][1], sim.render())
                )
        else:
            with DMCEnv(task, size=32, action_repeat=2, seed=seeds[1]) as sim:
                same_start = bool(np.array_equal(obs["pixels"][1], sim.reset(seed=seeds[1]).frame))
        features = env_to_policy_features(cfg)
        out[env] = {
            "gym_id": cfg.gym_id,
            "policy_features": {k: [f.type.name, list(f.shape)] for k, f in features.items()},
            "observation": {k: [str(v.dtype), list(v.shape)] for k, v in lerobot_obs.items()},
            "reset_info_is_success": np.asarray(info["is_success"]).tolist(),
            "step_info_has_is_success": "is_success" in step_info,
            "reward": np.asarray(reward).tolist(),
            "done": (terminated | truncated).tolist(),
            "max_episode_steps": vec.call("_max_episode_steps")[0],
            "render_fps": vec.metadata["render_fps"],
            "vector_env": type(vec).__name__,
            "render_shape": list(vec.call("render")[0].shape),
            "same_start_as_crobo": same_start,
        }
        vec.close()
    out["expert_replay"] = replay_expert("sdoor_open", [100_000, 100_001], 32)
    out["bad"] = {
        "kitchen_task": refusal(lambda: make_env_config("crobo_kitchen", task="open_fridge")),
        "kitchen_camera": refusal(lambda: make_env_config("crobo_kitchen", camera="default")),
        "dmc_task": refusal(lambda: make_env_config("crobo_dmc", task="hopper/hop")),
    }
    # Last, as it breaks this process's mujoco: a None in sys.modules makes find_spec answer
    # None, as for a package that is not installed.
    sys.modules["mujoco"] = None
    out["bad"]["kitchen_without_mujoco"] = refusal(lambda: make_env_config("crobo_kitchen"))
    out["bad"]["dmc_without_mujoco"] = refusal(lambda: make_env_config("crobo_dmc"))
    return out


def replay_expert(task: str, seeds: list[int], size: int) -> dict:
    """crobo's scripted expert run in crobo's own KitchenEnv on each seed, its actions replayed
    open loop in a 2-env vector env of the plugin made by LeRobot's make_env: per step, whether
    every frame, joint vector, reward (solved) and is_success is the same."""
    from lerobot.envs.factory import make_env

    from crobo.envs.kitchen import make
    from crobo.envs.kitchen.experts import make_expert

    crobo_runs = []  # per seed: actions (T, 9), frames (T + 1, S, S, 3), proprio, solved, success
    for seed in seeds:
        with make(task, camera="left_cap2", size=size) as sim:
            run = {"proprio": [sim.reset(seed=seed)], "frames": [sim.render()], "actions": []}
            run["solved"], run["success"], expert = [], [], make_expert(sim)
            for _ in range(sim.horizon):
                run["actions"].append(expert.act())  # (9,) float64, as the action space keeps
                result = sim.step(run["actions"][-1])
                run["proprio"].append(result.proprio)
                run["frames"].append(sim.render())
                run["solved"].append(result.solved)
                run["success"].append(sim.success)
            crobo_runs.append(run)
    cfg = env_config("kitchen", task, size)
    vec = make_env(cfg, n_envs=len(seeds), use_async_envs=False)[cfg.type][0]
    obs, _ = vec.reset(seed=seeds)
    same = [
        np.array_equal(obs["agent_pos"], np.stack([r["proprio"][0] for r in crobo_runs]))
        and np.array_equal(
            obs["pixels"]["left_cap2"], np.stack([r["frames"][0] for r in crobo_runs])
        )
    ]
    final_success = None
    for t in range(cfg.gym_kwargs["max_episode_steps"]):
        actions = np.stack([r["actions"][t] for r in crobo_runs])  # (2, 9)
        obs, reward, terminated, truncated, info = vec.step(actions)
        want_reward = [float(r["solved"][t]) for r in crobo_runs]
        want_success = [r["success"][t] for r in crobo_runs]
        if truncated.all():  # the last step: SAME_STEP autoreset put the next start in obs
            final_success = info["final_info"]["is_success"].tolist()
            same.append(reward.tolist() == want_reward and final_success == want_success)
            break
        same.append(
            np.array_equal(obs["agent_pos"], np.stack([r["proprio"][t + 1] for r in crobo_runs]))
            and np.array_equal(
                obs["pixels"]["left_cap2"], np.stack([r["frames"][t + 1] for r in crobo_runs])
            )
            and reward.tolist() == want_reward
            and info["is_success"].tolist() == want_success
        )
    vec.close()
    return {
        "steps_compared": len(same),
        "steps_equal": int(sum(same)),
        "crobo_success": [r["success"][-1] for r in crobo_runs],
        "crobo_solved_steps": [int(sum(r["solved"])) for r in crobo_runs],
        "lerobot_final_success": final_success,
    }


def write(env: str, task: str, root: Path, size: int, episodes: int, frames: int) -> dict:
    """A small LeRobot dataset recorded in the plugin's env with random actions (PNG frames):
    the keys lerobot-eval will feed the policy, and the dataset's action size."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.envs.utils import env_to_policy_features

    cfg = env_config(env, task, size)
    kwargs = dict(cfg.gym_kwargs)
    kwargs.pop("max_episode_steps")
    sim = gym.make(cfg.gym_id, **kwargs)
    features = {}
    for key, ft in env_to_policy_features(cfg).items():
        if ft.type.name == "VISUAL":
            features[key] = {
                "dtype": "image",
                "shape": (size, size, 3),
                "names": ["height", "width", "channels"],
            }
        else:
            features[key] = {"dtype": "float32", "shape": tuple(ft.shape), "names": None}
    ds = LeRobotDataset.create(REPO_ID, cfg.fps, features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    low, high = sim.action_space.low, sim.action_space.high
    for episode in range(episodes):
        obs, _ = sim.reset(seed=episode)
        for _ in range(frames):
            action = rng.uniform(low, high).astype(np.float32) * 0.5
            frame = {"action": action, "task": sim.unwrapped.task_description}
            if env == "kitchen":
                for cam, img in obs["pixels"].items():
                    frame[f"observation.images.{cam}"] = img
                frame["observation.state"] = obs["agent_pos"].astype(np.float32)
            else:
                frame["observation.image"] = obs["pixels"]
            ds.add_frame(frame)
            obs, *_ = sim.step(action)
        ds.save_episode()
    ds.finalize()
    sim.close()
    return {"root": str(root), "frames": ds.meta.total_frames, "features": sorted(features)}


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


def rollout(env: str, task: str, size: int, policy_dir: Path, seed: int, episodes: int) -> dict:
    """crobo's own rollouts (KitchenSuite / DMCSuite.run_episode, the code `crobo eval bc` runs)
    of a LeRobot crobo policy on seeds seed, seed + 1, ...: lerobot-eval's per-episode seeds."""
    import lerobot_policy_crobo  # noqa: F401  registers the policy type
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot_policy_crobo import CroboPolicy

    import crobo.envs.kitchen as crobo_kitchen
    from crobo.evaluation.bc.dmc import DMCSuite
    from crobo.evaluation.bc.kitchen import KitchenSuite

    policy = CroboPolicy.from_pretrained(policy_dir).eval()
    _, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    featurizer, head = LeRobotImageFeaturizer(policy), HeadThenUnnormalize(policy, post)
    seeds = [seed + i for i in range(episodes)]
    if env == "dmc":
        suite = DMCSuite(history=1)  # the LeRobot policy sees one frame, no flare history
        settings = {"size": size, "action_repeat": 2, "max_steps": None}
        returns = [suite.run_episode(task, s, featurizer, head, settings) for s in seeds]
        return {"seeds": seeds, "returns": returns, "mean_return": suite.aggregate(returns)}
    made = []  # the envs run_episode makes, to read their solved-step counts afterwards
    crobo_make = crobo_kitchen.make

    def spy(*args, **kwargs):
        made.append(crobo_make(*args, **kwargs))
        return made[-1]

    crobo_kitchen.make = spy
    camera = featurizer.key.removeprefix("observation.images.")
    settings = {"camera": camera, "size": size}
    scores = [KitchenSuite().run_episode(task, s, featurizer, head, settings) for s in seeds]
    return {
        "seeds": seeds,
        "successes": [score == 100.0 for score in scores],
        "solved_steps": [sim.solved_steps for sim in made],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("envs", "write", "rollout"))
    p.add_argument("--env", choices=("kitchen", "dmc"), default="dmc")
    p.add_argument("--task", default="reacher/easy")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--root", type=Path, help="write: the dataset folder")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--policy", type=Path, help="rollout: a pretrained_model folder")
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args(argv)
    if args.what == "envs":
        out = check_envs()
    elif args.what == "write":
        out = write(args.env, args.task, args.root, args.size, args.episodes, args.frames)
    else:
        out = rollout(args.env, args.task, args.size, args.policy, args.seed, args.episodes)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
