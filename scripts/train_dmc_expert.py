"""Train a DMC expert with stable-baselines3 SAC on the flattened state; export the actor.

    PYTHONPATH=src nice -n 19 python scripts/train_dmc_expert.py \
        --task walker/stand --steps 300000 \
        > runs/dmc_experts/walker_stand.log 2>&1 &
    MUJOCO_GL=egl PYTHONPATH=src python scripts/train_dmc_expert.py \
        --task cheetah/run --steps 1000000 --action-repeat 2      # the official script's fifth

Works on any registered task; --steps defaults to the task's entry in
`crobo.envs.dmc_experts.TRAIN_STEPS`, --action-repeat to 2 (CortexBench's demos). Needs the `rl`
extra (pip install 'crobo[rl]'). Run it again with the same arguments to resume: the SAC model,
its optimiser and replay buffer are checkpointed into --work-dir every --ckpt-minutes (temp file
+ rename). Every --eval-every steps the deterministic actor is copied into a crobo StateMLP and
scored on --eval-episodes fixed seeds (the curve so far drawn to <work-dir>/curve.png); when the
mean return beats the best so far it is written
to --export-root (default src/crobo/assets/experts/)<domain>_<task>.safetensors with a JSON holding
that measured return, the seeds and this command. A run at another action repeat than the expert
already there is refused before it trains: retrain into --export-root runs/dmc_experts/candidates
and ship it with scripts/score_dmc_experts.py --promote once it reaches its target. Torch runs
on one thread.

reacher/easy has a scripted expert: `--task reacher/easy` only scores it on --eval-episodes
seeds and writes reacher_easy.json (no weights).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from crobo.envs.dmc import DEFAULT_ACTION_REPEAT, DMCEnv, get_task
from crobo.envs.dmc_experts import (
    EXPERT_DIR,
    TRAIN_STEPS,
    MLPExpert,
    ReacherExpert,
    StateMLP,
    evaluate_expert,
    expert_path,
    load_expert,
    save_mlp_expert,
    write_expert_info,
)


class StateEnv(gym.Env):
    """gymnasium view of a DMCEnv on state; dm_control's time limit is a truncation, not a
    termination."""

    def __init__(self, task: str, action_repeat: int, seed: int) -> None:
        self.env = DMCEnv(task, action_repeat=action_repeat, seed=seed, render=False)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.env.state_dim,), np.float32)
        self.action_space = gym.spaces.Box(
            self.env.action_low, self.env.action_high, dtype=np.float32
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.env.reset(seed=seed).state, {}

    def step(self, action):
        step = self.env.step(action)
        return step.state, step.reward, False, step.last, {}

    def close(self) -> None:
        self.env.close()


def actor_to_mlp(model) -> StateMLP:
    """Copy SAC's deterministic actor (latent_pi -> mu, then tanh) into a crobo StateMLP."""
    actor = model.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    mlp = StateMLP(
        linears[0].in_features,
        linears[-1].out_features,
        tuple(m.out_features for m in linears[:-1]),
    )
    targets = [m for m in mlp.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for dst, src in zip(targets, linears):
            dst.weight.copy_(src.weight)
            dst.bias.copy_(src.bias)
    return mlp


def atomic_save(save, path: Path) -> None:
    """save(tmp_path) then rename, so a kill mid-write keeps the previous checkpoint."""
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    save(str(tmp))
    tmp.replace(path)


def plot_curve(history: list[dict], task: str, action_repeat: int, path: Path) -> None:
    """The learning curve (mean return on the selection seeds at each evaluation) as a PNG;
    skipped with a note when matplotlib (crobo's `analysis` extra) is not installed."""
    try:
        from crobo.figures import pyplot, save_figure

        plt = pyplot()
    except ImportError:
        print(f"matplotlib is not installed: no learning curve at {path}", flush=True)
        return
    fig, ax = plt.subplots(figsize=(5, 3))
    steps_k = [h["step"] / 1000 for h in history]
    ax.plot(steps_k, [h["mean_return"] for h in history], marker="o", ms=3)
    ax.set(
        xlabel="SAC steps, thousands (agent decisions)",
        ylabel="mean return, selection seeds",
        title=f"{task}, action repeat {action_repeat}",
    )
    ax.grid(alpha=0.3)
    save_figure(fig, path)


def score_scripted(args: argparse.Namespace, eval_seeds: list[int], command: str) -> int:
    """Score the scripted reacher expert and record the result beside the learned ones."""
    expert = ReacherExpert()
    returns = evaluate_expert(expert, args.task, eval_seeds, args.action_repeat)
    info = {
        "task": args.task,
        "mean_return": float(np.mean(returns)),
        "returns": returns,
        "eval_seeds": eval_seeds,
        "action_repeat": args.action_repeat,
        "algorithm": "scripted: analytic two-link IK + joint-space PD",
        "gains": {"kp": expert.kp, "kd": expert.kd},
        "command": command,
    }
    path = write_expert_info(args.task, info, args.export_root)
    print(
        f"scripted reacher/easy expert: mean return {info['mean_return']:.1f} over {len(returns)} "
        f"episodes -> {path}"
    )
    return 0


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="total environment steps (agent decisions); default: the task's TRAIN_STEPS entry",
    )
    p.add_argument("--action-repeat", type=int, default=DEFAULT_ACTION_REPEAT)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--work-dir",
        type=Path,
        default=None,
        help="checkpoints; default runs/dmc_experts/<domain>_<task>",
    )
    p.add_argument("--export-root", type=Path, default=EXPERT_DIR)
    p.add_argument("--ckpt-minutes", type=float, default=5.0)
    p.add_argument("--eval-every", type=int, default=20_000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--buffer", type=int, default=300_000)
    p.add_argument("--threads", type=int, default=1)
    return p.parse_args(argv)


def refuse_replacing_another_repeat(task: str, action_repeat: int, export_root: Path) -> None:
    """Stop before training when `export_root` holds an expert for `task` trained at another
    action repeat: every evaluation that beats it would overwrite it, so a half-trained actor
    could take away an expert that reaches its target at its own repeat. Such a retraining
    exports into a candidates folder, and score_dmc_experts.py --promote ships it at its target."""
    exported = expert_path(task, export_root).with_suffix(".json")
    if not exported.is_file():
        return
    try:
        shipped_repeat = int(json.loads(exported.read_text()).get("action_repeat", 1))
    except (ValueError, TypeError, AttributeError) as err:
        raise SystemExit(f"cannot read the exported expert's record {exported}: {err}") from err
    if shipped_repeat != action_repeat:
        raise SystemExit(
            f"{exported} holds a {task} expert trained at action repeat {shipped_repeat}; this "
            f"run trains at {action_repeat} and would overwrite it with its first evaluation "
            f"that beats it, however far from its target. Export elsewhere, e.g. --export-root "
            f"runs/dmc_experts/candidates, and ship it once it reaches its target with "
            f"scripts/score_dmc_experts.py --tasks {task} --root runs/dmc_experts/candidates "
            f"--promote."
        )


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    if args.task != "reacher/easy":  # scripted: its record is only re-scored
        refuse_replacing_another_repeat(args.task, args.action_repeat, args.export_root)
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(args.threads)
    spec = get_task(args.task)
    command = "PYTHONPATH=src python scripts/train_dmc_expert.py " + " ".join(
        shlex.quote(a) for a in argv
    )
    eval_seeds = list(range(10_000, 10_000 + args.eval_episodes))  # disjoint from demo seeds
    if args.task == "reacher/easy":
        return score_scripted(args, eval_seeds, command)
    if args.steps is None and args.task not in TRAIN_STEPS:
        raise SystemExit(f"--steps is needed: {args.task} has no entry in TRAIN_STEPS")
    total = TRAIN_STEPS[args.task] if args.steps is None else args.steps
    if args.steps is None:  # the recorded command stays exact if TRAIN_STEPS changes later
        command += f" --steps {total}"
    work = args.work_dir or Path("runs/dmc_experts") / f"{spec.domain}_{spec.task}"
    work.mkdir(parents=True, exist_ok=True)
    state_path, model_path, buffer_path = (
        work / "state.json",
        work / "model.zip",
        work / "buffer.pkl",
    )
    state = (
        json.loads(state_path.read_text())
        if state_path.is_file()
        else {"best": -1.0, "history": []}
    )
    exported = args.export_root / f"{spec.domain}_{spec.task}.json"
    if exported.is_file():  # never replace a shipped expert with a worse one after a resume
        shipped = json.loads(exported.read_text())
        if shipped.get("eval_seeds") == eval_seeds:  # same repeat: refused above otherwise
            state["best"] = max(state["best"], float(shipped["mean_return"]))
        else:  # scored on other seeds: score it on these
            returns = evaluate_expert(
                load_expert(args.task, args.export_root), args.task, eval_seeds, args.action_repeat
            )
            print(
                f"shipped expert ({shipped.get('action_repeat', 1)}-step action repeat, "
                f"{shipped['mean_return']:.1f} on its {len(shipped.get('eval_seeds', []))} seeds): "
                f"{np.mean(returns):.1f} at action repeat {args.action_repeat} on these "
                f"{len(eval_seeds)} seeds; a new one must beat that",
                flush=True,
            )
            state["best"] = max(state["best"], float(np.mean(returns)))
    env = StateEnv(args.task, args.action_repeat, args.seed)

    if model_path.is_file():
        model = SAC.load(str(model_path), env=env, device="cpu")
        if buffer_path.is_file():
            model.load_replay_buffer(str(buffer_path))
        print(
            f"resumed at step {model.num_timesteps} (best so far {state['best']:.1f})", flush=True
        )
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=3e-4,
            buffer_size=args.buffer,
            batch_size=256,
            learning_starts=5_000,
            tau=0.005,
            gamma=0.99,
            policy_kwargs={"net_arch": [256, 256]},
            seed=args.seed,
            device="cpu",
            verbose=0,
        )

    def checkpoint() -> None:
        atomic_save(model.save, model_path)
        atomic_save(model.save_replay_buffer, buffer_path)
        state_path.write_text(json.dumps(state, indent=1))

    class Monitor(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0, self.n0, self.last_ckpt = time.time(), self.num_timesteps, time.time()

        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n % 2_000 == 0:
                rate = (n - self.n0) / max(time.time() - self.t0, 1e-6)
                eta = (total - n) / max(rate, 1e-6) / 60
                print(f"step {n}/{total}  {rate:.0f} steps/s  ETA {eta:.0f} min", flush=True)
            if n % args.eval_every == 0:
                mlp = actor_to_mlp(model)
                returns = evaluate_expert(
                    MLPExpert(args.task, mlp), args.task, eval_seeds, args.action_repeat
                )
                mean = float(np.mean(returns))
                state["history"].append({"step": n, "mean_return": mean})
                plot_curve(state["history"], args.task, args.action_repeat, work / "curve.png")
                print(
                    f"eval step {n}: mean return {mean:.1f} over {len(returns)} episodes",
                    flush=True,
                )
                if mean > state["best"]:
                    state["best"] = mean
                    save_mlp_expert(
                        mlp,
                        args.task,
                        {
                            "task": args.task,
                            "mean_return": mean,
                            "returns": returns,
                            "eval_seeds": eval_seeds,
                            "action_repeat": args.action_repeat,
                            "train_steps": n,
                            "algorithm": "SAC (stable-baselines3)",
                            "command": command,
                        },
                        args.export_root,
                    )
                    print(f"exported expert (mean return {mean:.1f})", flush=True)
            if time.time() - self.last_ckpt > args.ckpt_minutes * 60:
                checkpoint()
                self.last_ckpt = time.time()
            return True

    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Monitor(), reset_num_timesteps=False)
        checkpoint()
    if state["history"]:  # also redraws a finished run's curve when the command is run again
        plot_curve(state["history"], args.task, args.action_repeat, work / "curve.png")
    print(f"done: {model.num_timesteps} steps, best mean return {state['best']:.1f}", flush=True)
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
