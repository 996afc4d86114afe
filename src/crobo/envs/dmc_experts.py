"""Experts that produce the DMC demonstrations: scripted (reacher/easy) or a learned state MLP.

    # reads assets/experts/walker_stand.safetensors + .json
    expert = load_expert("walker/stand")
    action = expert.act(env, step.state)        # (A,) float32 in the action box

Learned experts are SAC actors trained on the flattened state (scripts/train_dmc_expert.py);
only the deterministic actor is shipped, as a small MLP state dict in safetensors, so loading
needs neither stable-baselines3 nor pickle. Each weight file has a JSON beside it with the
measured mean return and the exact command that produced it. Every task of the registry ships
an expert; a task whose weights are missing (a trimmed install, say) fails to load with the
command that trains its expert (`train_command`).
"""

from __future__ import annotations

import hashlib
import json
import shlex
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, TASKS, DMCEnv, get_task
from crobo.errors import CheckpointError, ConfigError

EXPERT_DIR = Path(str(resources.files("crobo") / "assets" / "experts"))

# SAC training length of each learned expert, in agent decisions at action repeat 2 (CortexBench's
# demos act every 2nd control step): scripts/train_dmc_expert.py's default --steps, which
# scripts/train_dmc_experts.sh uses. The best actor so far is exported at every evaluation, so a
# run stopped early keeps it. cheetah/run (the official eval_run.sh's fifth task) has walker/walk's
# budget; its shipped expert was stopped at 400k of these steps (docs/bc_dmc.md).
TRAIN_STEPS = {
    "walker/stand": 300_000,
    "finger/spin": 500_000,
    "walker/walk": 1_000_000,
    "cheetah/run": 1_000_000,
}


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

    def __init__(
        self, state_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256)
    ) -> None:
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
        # tanh gives [-1, 1]; map onto the task's box (every registered task uses [-1, 1]).
        return env.action_low + (out + 1.0) * 0.5 * (env.action_high - env.action_low)


class ReacherExpert:
    """Scripted reacher/easy: analytic two-link inverse kinematics, then joint-space PD.

    The target's joint angles come from the law of cosines on the two links (lengths read from
    the model), taking the elbow solution nearer the current pose; the action is
    kp * angle error (the free shoulder's wrapped) - kd * joint velocity, clipped. A target out of
    reach (or too near the base for the elbow's range) is aimed at along its direction.
    (Jacobian-transpose force control, tried first,
    stalls with saturated actions when the target lies near the base and the arm is straight.)
    """

    name = "reacher/easy:scripted"

    def __init__(self, kp: float = 8.0, kd: float = 0.6) -> None:
        self.kp = kp
        self.kd = kd

    @staticmethod
    def target_angles(
        l1: float, l2: float, elbow_limit: float, goal: np.ndarray, q: np.ndarray
    ) -> np.ndarray:
        """(2,) shoulder and elbow angles that put the fingertip at `goal` (xy, base frame), or
        as near as the elbow's range allows (targets close to the base need more fold)."""
        r = float(np.clip(np.linalg.norm(goal), 1e-6, l1 + l2 - 1e-6))
        cos_elbow = float(np.clip((r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0))
        fold = min(float(np.arccos(cos_elbow)), elbow_limit)
        best, best_dist = None, np.inf
        for elbow in (fold, -fold):
            shoulder = np.arctan2(goal[1], goal[0]) - np.arctan2(
                l2 * np.sin(elbow), l1 + l2 * np.cos(elbow)
            )
            angles = np.array([shoulder, elbow])
            dist = float(np.abs(joint_error(angles, q)).sum())
            if dist < best_dist:
                best, best_dist = angles, dist
        return best

    def act(self, env: DMCEnv, state: np.ndarray) -> np.ndarray:
        named = env.physics.named
        l1 = float(np.linalg.norm(named.model.body_pos["hand"][:2]))  # shoulder -> elbow
        l2 = float(np.linalg.norm(named.model.body_pos["finger"][:2]))  # elbow -> fingertip
        base = named.data.xpos["arm"][:2]
        elbow_limit = float(env.physics.model.jnt_range[1, 1]) - 0.05  # radians, symmetric range
        q, qvel = (
            env.physics.data.qpos[:2],
            state[4:6],
        )  # state = position (2), to_target (2), velocity (2)
        finger = named.data.geom_xpos["finger"][:2]
        goal = finger + state[2:4] - base  # to_target = target - finger, in xy
        error = joint_error(self.target_angles(l1, l2, elbow_limit, goal, q), q)
        action = self.kp * error - self.kd * qvel  # (2,)
        return np.clip(action, env.action_low, env.action_high).astype(np.float32)


def joint_error(target: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(2,) target - q; the shoulder turns freely, so its error is wrapped to [-pi, pi); the
    elbow is limited and cannot go round, so its error is not."""
    error = np.asarray(target, dtype=float) - q
    error[0] = (error[0] + np.pi) % (2 * np.pi) - np.pi
    return error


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
    save_file(
        tensors, str(tmp), metadata={"task": task, "format": "crobo-dmc-expert", "version": "1"}
    )
    tmp.replace(path)
    write_expert_info(task, info, root)
    return path


def write_expert_info(task: str, info: dict, root: Path | None = None) -> Path:
    """Write an expert's JSON (measured returns, how it was made) beside its weights, via a temp
    file renamed into place; the scripted reacher has the JSON only."""
    meta = expert_path(task, root).with_suffix(".json")
    meta.parent.mkdir(parents=True, exist_ok=True)
    tmp = meta.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(info, indent=2) + "\n")
    tmp.replace(meta)
    return meta


def train_command(task: str, root: Path | None = None) -> str:
    """The shell command, run from the repository root, that trains `task`'s expert and writes
    it under `root` (default: the shipped experts' folder)."""
    get_task(task)
    args = ["--task", task]
    if task in TRAIN_STEPS:
        args += ["--steps", str(TRAIN_STEPS[task])]
    args += ["--action-repeat", str(DEFAULT_ACTION_REPEAT)]
    if root is not None and Path(root).resolve() != EXPERT_DIR.resolve():
        args += ["--export-root", shlex.quote(str(root))]
    return "MUJOCO_GL=egl PYTHONPATH=src python scripts/train_dmc_expert.py " + " ".join(args)


def load_mlp_expert(task: str, root: Path | None = None) -> MLPExpert:
    """Load a learned expert's StateMLP; a missing or corrupt file raises CheckpointError."""
    from safetensors.torch import load

    path = expert_path(task, root)
    if not path.is_file():
        raise CheckpointError(
            f"there is no expert for {task}: no weights at {path}. Train one from the repository "
            f"root (needs `pip install 'crobo[rl]'`, hours on one core; run the same command again "
            f"to resume from its last checkpoint) with:\n    {train_command(task, root)}"
        )
    data = path.read_bytes()  # read once: the tensors and the digest in the expert's name
    try:
        tensors = load(data)
    except Exception as err:  # safetensors raises its own error types for corrupt headers
        raise CheckpointError(f"cannot read expert weights {path}: {err}") from err
    weights = sorted(k for k in tensors if k.endswith(".weight"))
    shapes = [tensors[k].shape for k in sorted(weights, key=lambda k: int(k.split(".")[1]))]
    hidden = tuple(int(s[0]) for s in shapes[:-1])
    model = StateMLP(int(shapes[0][1]), int(shapes[-1][0]), hidden)
    model.load_state_dict(tensors)
    # the name carries the weights' digest: a demo folder recorded by one expert is not extended
    # by another (a retrained expert keeps its file name)
    digest = hashlib.sha256(data).hexdigest()[:12]
    return MLPExpert(f"{task}:mlp:{digest}", model)


def load_expert(task: str, root: Path | None = None) -> Expert:
    """The expert for a task: scripted for reacher/easy, the shipped MLP for the others."""
    if task not in TASKS:
        raise ConfigError(f"unknown DMC task '{task}'. Valid: {', '.join(TASKS)}")
    if task == "reacher/easy":
        return ReacherExpert()
    return load_mlp_expert(task, root)


def evaluate_expert(
    expert: Expert, task: str, seeds: list[int], action_repeat: int = 1
) -> list[float]:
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
