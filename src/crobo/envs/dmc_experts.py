"""Experts that produce the DMC demonstrations: scripted (reacher/easy) or a learned state MLP.

    expert = load_expert("walker/stand")        # reads assets/experts/walker_stand.safetensors + .json
    action = expert.act(env, step.state)        # (A,) float32 in the action box

Learned experts are SAC actors trained on the flattened state (scripts/train_dmc_expert.py);
only the deterministic actor is shipped, as a small MLP state dict in safetensors, so loading
needs neither stable-baselines3 nor pickle. Each weight file has a JSON beside it with the
measured mean return and the exact command that produced it.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from crobo.envs.dmc import TASKS, DMCEnv, get_task
from crobo.errors import CheckpointError, ConfigError

EXPERT_DIR = Path(str(resources.files("crobo") / "assets" / "experts"))


class Expert(Protocol):
    """What the demo recorder needs from an expert."""

    name: str

    def act(self, env: DMCEnv, state: np.ndarray) -> np.ndarray: ...  # (S,) -> (A,) float32


class StateMLP(nn.Module):
    """The SAC actor's mean path: state (B, S) -> tanh(MLP) (B, A), actions in [-1, 1].

    Args:
        state_dim: S, flattened observation size.
        action_dim: A.
        hidden: widths of the hidden ReLU layers.
    """

    def __init__(self, state_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = state_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, action_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(state))  # (B, A)


class MLPExpert:
    """A learned expert: a StateMLP acting on the flattened state, deterministic."""

    def __init__(self, name: str, model: StateMLP) -> None:
        self.name = name
        self.model = model.eval()

    @torch.no_grad()
    def act(self, env: DMCEnv, state: np.ndarray) -> np.ndarray:
        out = self.model(torch.as_tensor(state, dtype=torch.float32)[None])[0].numpy()
        # tanh gives [-1, 1]; map onto the task's box (all four tasks use [-1, 1], kept general).
        return env.action_low + (out + 1.0) * 0.5 * (env.action_high - env.action_low)


class ReacherExpert:
    """Scripted reacher/easy: operational-space PD control of the fingertip toward the target.

    The fingertip Jacobian J (2 x 2, xy) maps a desired Cartesian force kp * to_target to joint
    torques J^T f; joint damping -kd * qvel stops overshoot. The state's `to_target` entry is
    the target minus the finger in xy, so the control uses the observation plus J.
    """

    name = "reacher/easy:scripted"

    def __init__(self, kp: float = 800.0, kd: float = 1.0) -> None:
        self.kp = kp
        self.kd = kd

    def act(self, env: DMCEnv, state: np.ndarray) -> np.ndarray:
        import mujoco

        physics = env.physics
        model, data = physics.model.ptr, physics.data.ptr
        finger = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "finger")
        jacp = np.zeros((3, model.nv))  # (3, nv) d(finger position)/d(qpos)
        mujoco.mj_jacGeom(model, data, jacp, None, finger)
        to_target, qvel = state[2:4], state[4:6]  # state = position (2), to_target (2), velocity (2)
        # Gains are in action units (the actuators' gear turns an action of 1 into 0.05 N m).
        action = jacp[:2, :2].T @ (self.kp * to_target) - self.kd * qvel  # (2,)
        return np.clip(action, env.action_low, env.action_high).astype(np.float32)


def expert_path(task: str, root: Path | None = None) -> Path:
    """Where a learned expert's weights live: <root>/<domain>_<task>.safetensors."""
    spec = get_task(task)
    return (root or EXPERT_DIR) / f"{spec.domain}_{spec.task}.safetensors"


def save_mlp_expert(model: StateMLP, task: str, info: dict, root: Path | None = None) -> Path:
    """Write weights (safetensors) and info (JSON), each to a temp file renamed into place."""
    from safetensors.torch import save_file

    path = expert_path(task, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp), metadata={"task": task, "format": "crobo-dmc-expert", "version": "1"})
    tmp.replace(path)
    meta = path.with_suffix(".json")
    tmp_meta = meta.with_suffix(".json.tmp")
    tmp_meta.write_text(json.dumps(info, indent=2) + "\n")
    tmp_meta.replace(meta)
    return path


def load_mlp_expert(task: str, root: Path | None = None) -> MLPExpert:
    """Load a learned expert's StateMLP; a missing or corrupt file raises CheckpointError."""
    from safetensors.torch import load_file

    path = expert_path(task, root)
    if not path.is_file():
        raise CheckpointError(f"no expert weights for {task} at {path}. Train one with "
                              f"scripts/train_dmc_expert.py --task {task}")
    try:
        tensors = load_file(str(path))
    except Exception as err:  # safetensors raises its own error types for corrupt headers
        raise CheckpointError(f"cannot read expert weights {path}: {err}") from err
    weights = sorted(k for k in tensors if k.endswith(".weight"))
    shapes = [tensors[k].shape for k in sorted(weights, key=lambda k: int(k.split(".")[1]))]
    hidden = tuple(int(s[0]) for s in shapes[:-1])
    model = StateMLP(int(shapes[0][1]), int(shapes[-1][0]), hidden)
    model.load_state_dict(tensors)
    return MLPExpert(f"{task}:mlp", model)


def load_expert(task: str, root: Path | None = None) -> Expert:
    """The expert for a task: scripted for reacher/easy, the shipped MLP for the others."""
    if task not in TASKS:
        raise ConfigError(f"unknown DMC task '{task}'. Valid: {', '.join(TASKS)}")
    if task == "reacher/easy":
        return ReacherExpert()
    return load_mlp_expert(task, root)


def evaluate_expert(expert: Expert, task: str, seeds: list[int], action_repeat: int = 1) -> list[float]:
    """Episode returns of an expert on state (no rendering), one episode per seed."""
    returns = []
    with DMCEnv(task, action_repeat=action_repeat, render=False) as env:
        for seed in seeds:
            step, total = env.reset(seed=seed), 0.0
            while not step.last:
                step = env.step(expert.act(env, step.state))
                total += step.reward
            returns.append(total)
    return returns
