"""Run in .venv-lerobot (it imports lerobot and the env plugin): checks of the env plugin
plugins/lerobot_env_crobo through LeRobot's own config parsing and make_env, and crobo's
scripted kitchen expert replayed through it. Driven by test_lerobot_env.py (whose
lerobot-eval against crobo's rollout runs scripts/lerobot_agreement.py); by hand:

    .venv-lerobot/bin/python tests/integrations/lerobot_crobo_envs.py envs

It prints one JSON line last.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import make_dataclass

import numpy as np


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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("envs",))
    p.parse_args(argv)
    print(json.dumps(check_envs()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
