"""Two harnesses, one answer: a crobo policy trained by `lerobot-train` on crobo's exported
expert demonstrations, scored by `lerobot-eval` and by crobo's own rollout of the same seeds,
episode by episode. Run in .venv-lerobot (scripts/lerobot_agreement.py):

    .venv-lerobot/bin/python scripts/lerobot_agreement.py row --cache agreement \
        --task reacher/easy --encoder random:tiny-6/8@64 --demos 5 --steps 100 --episodes 5
    .venv-lerobot/bin/python scripts/lerobot_agreement.py row --cache agreement \
        --task sdoor_open --camera left_cap2 --encoder runs/demo/pretrain --demos 25 \
        --steps 20000 --episodes 50
    .venv-lerobot/bin/python scripts/lerobot_agreement.py table --cache agreement

One row, five stages, each skipped when its output exists (a killed row resumes where it
stopped; the crobo rollout episode by episode):

    demos/<suite>-<task>[-<camera>]-<size>px-seed<s>/   crobo demos kitchen|dmc (shared by rows)
    datasets/<demos>-n<D>/                              crobo demos export --episodes D
    runs/<dataset>-<encoder>-t<T>-b<B>/train/           lerobot-train --policy.type=crobo
    runs/<...>/eval-seed<S>-n<N>/lerobot/               lerobot-eval --eval.batch_size=1
    runs/<...>/eval-seed<S>-n<N>/crobo_rollout.json     KitchenSuite / DMCSuite.run_episode
    runs/<...>/eval-seed<S>-n<N>/row.json, row.md       per-episode results, figures, times

Batches of one env: with more, the head multiplies an (n, I) batch where crobo's rollout
multiplies (1, I), the CPU rounds differently and the trajectories drift (docs/lerobot.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from crobo.errors import ConfigError
from crobo.evaluation.lerobot import report
from crobo.evaluation.lerobot.stages import (
    Progress,
    StageFailed,
    read_seconds,
    run_logged,
    tqdm_progress,
    write_seconds,
)

WRITERS = ("auto", "lerobot", "crobo")


@dataclass(frozen=True)
class Row:
    """One row: what is recorded, trained and scored (suite follows from the task)."""

    task: str
    encoder: str
    demos: int
    steps: int
    episodes: int
    seed: int | None = None  # lerobot-eval --seed; None: crobo eval bc's first rollout seed
    camera: str | None = None  # kitchen only; None: left_cap2
    size: int = 64  # rendered side, demos and evaluation alike
    batch_size: int = 32
    demo_seed: int = 0
    demo_steps: int | None = None  # DMC only: cut each demo (tests); evaluation is full length
    writer: str = "auto"
    device: str = "cpu"

    @property
    def suite(self) -> str:
        return "dmc" if "/" in self.task else "kitchen"


def check(row: Row) -> Row:
    """The row with its defaults filled in; a bad value is one ConfigError naming it."""
    from crobo.envs import dmc, kitchen
    from crobo.envs.kitchen import CAMERAS
    from crobo.evaluation.bc.dmc import EVAL_SEED_BASE as DMC_SEED
    from crobo.evaluation.bc.kitchen import EVAL_SEED_BASE as KITCHEN_SEED

    if row.task not in kitchen.TASKS and row.task not in dmc.TASKS:
        raise ConfigError(
            f"--task {row.task!r} is neither a Franka Kitchen task ({', '.join(kitchen.TASKS)}) "
            f"nor a DMC task ({', '.join(dmc.TASKS)})"
        )
    for name in ("demos", "steps", "episodes", "batch_size"):
        if getattr(row, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(row, name)}")
    if row.size < 8:
        raise ConfigError(f"--size must be at least 8 pixels, got {row.size}")
    if row.writer not in WRITERS:
        raise ConfigError(f"--writer {row.writer!r} is not one of {', '.join(WRITERS)}")
    check_encoder(row.encoder)
    if row.suite == "dmc":
        if row.camera is not None:
            raise ConfigError(f"--camera is for kitchen tasks; {row.task} has one camera")
        seed = DMC_SEED if row.seed is None else row.seed
        return dataclasses.replace(row, seed=seed)
    if row.demo_steps is not None:
        raise ConfigError("--demo-steps is for DMC tasks; a kitchen demo is its 50 steps")
    camera = row.camera or "left_cap2"
    if camera not in CAMERAS:
        raise ConfigError(f"--camera {camera!r} is not one of {', '.join(CAMERAS)}")
    seed = KITCHEN_SEED if row.seed is None else row.seed
    return dataclasses.replace(row, camera=camera, seed=seed)


def check_encoder(spec: str) -> None:
    """A random: spec in crobo's grammar, a hub or local-dir spec, or a path that exists (the
    encoder is built by lerobot-train, later; a typo should not wait for it)."""
    from crobo.encoders import RANDOM_SPEC

    if spec.startswith("random:"):
        if not RANDOM_SPEC.match(spec):
            raise ConfigError(
                f"--encoder {spec!r} is not random:<size>[-<blocks>][/<patch>@<side>][:<seed>], "
                "e.g. random:tiny-6/8@64"
            )
    elif is_path_spec(spec) and not Path(spec).exists():
        raise ConfigError(
            f"--encoder {spec}: no such run folder or file (or give random:..., hf-hub:..., "
            "local-dir:...)"
        )


def require_lerobot() -> Path:
    """The bin folder of this Python's lerobot-train and lerobot-eval."""
    missing = [
        m
        for m in ("lerobot", "lerobot_env_crobo", "lerobot_policy_crobo")
        if importlib.util.find_spec(m) is None
    ]
    bin_dir = Path(sys.executable).parent
    if missing or not (bin_dir / "lerobot-eval").exists():
        raise ConfigError(
            f"this Python ({sys.executable}) lacks {', '.join(missing) or 'lerobot-eval'}: run "
            "with .venv-lerobot/bin/python (bash scripts/setup_lerobot_env.sh)"
        )
    return bin_dir


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._]+", "-", text).strip("-")


@dataclass(frozen=True)
class Paths:
    demos: Path
    dataset: Path
    train: Path
    lerobot_eval: Path
    crobo_rollout: Path
    row: Path

    @property
    def pretrained(self) -> Path:
        return self.train / "checkpoints" / "last" / "pretrained_model"


def paths(cache: Path, row: Row) -> Paths:
    """Where each stage's output lives: named by what made it, so rows share what they can."""
    cut = f"-{row.demo_steps}steps" if row.demo_steps else ""
    where = f"-{row.camera}" if row.camera else ""
    demos = f"{row.suite}-{slug(row.task)}{where}-{row.size}px-seed{row.demo_seed}{cut}"
    dataset = f"{demos}-n{row.demos}"
    encoder = encoder_arg(row.encoder)
    digest = hashlib.sha1(encoder.encode()).hexdigest()[:8]
    # a path is named by its last two parts, however it was typed (runs/demo/pretrain, its
    # absolute path and ./runs/demo/pretrain/ are one encoder, one folder); the digest tells
    # apart two encoders whose names agree
    name = "/".join(Path(encoder).parts[-2:]) if is_path_spec(encoder) else encoder
    run = cache / "runs" / f"{dataset}-{slug(name)[:40]}-{digest}-t{row.steps}-b{row.batch_size}"
    scored = run / f"eval-seed{row.seed}-n{row.episodes}"
    return Paths(
        cache / "demos" / demos,
        cache / "datasets" / dataset,
        run / "train",
        scored / "lerobot",
        scored / "crobo_rollout.json",
        scored / "row.json",
    )


def is_path_spec(spec: str) -> bool:
    """Whether an encoder spec names a file or run folder (not random:, hf-hub: or local-dir:)."""
    return not spec.startswith(("random:", "hf-hub:", "local-dir:"))


def encoder_arg(spec: str) -> str:
    """A path spec made absolute (lerobot-train resolves it; the run folder's name hashes it)."""
    return str(Path(spec).resolve()) if is_path_spec(spec) else spec


def skipped(stage: str, output: Path) -> None:
    print(f"[{stage}] done before: {output}", flush=True)


def demo_count(folder: Path) -> int:
    index = folder / "index.json"
    return len(json.loads(index.read_text())["episodes"]) if index.is_file() else 0


def record_demos(row: Row, p: Paths, env: dict) -> None:
    if demo_count(p.demos) >= row.demos:
        return skipped("demos", p.demos)
    cmd = [sys.executable, "-m", "crobo", "demos", row.suite, row.task]
    if row.suite == "kitchen":
        cmd += ["--camera", row.camera]
    cmd += ["--episodes", str(row.demos), "--out", str(p.demos), "--size", str(row.size)]
    cmd += ["--seed", str(row.demo_seed)]
    if row.demo_steps:
        cmd += ["--max-steps", str(row.demo_steps)]
    seconds = timed("demos", cmd, p.demos.parent / "logs" / f"{p.demos.name}.log", env)
    write_seconds(p.demos, seconds, cmd)


def export(row: Row, p: Paths, env: dict) -> None:
    if (p.dataset / "meta" / "info.json").is_file():
        return skipped("export", p.dataset)
    cmd = [sys.executable, "-m", "crobo", "demos", "export", str(p.demos), "--out", str(p.dataset)]
    cmd += ["--episodes", str(row.demos), "--repo-id", f"crobo/{p.dataset.name}"]
    cmd += ["--writer", row.writer, "--force"]  # --force: only a dataset, never a foreign folder
    seconds = timed("export", cmd, p.dataset.parent / "logs" / f"{p.dataset.name}.log", env)
    write_seconds(p.dataset, seconds, cmd)


def train(row: Row, p: Paths, bin_dir: Path, env: dict) -> None:
    if (p.pretrained / "model.safetensors").is_file():
        return skipped(
            "train", p.train
        )  # lerobot-train points checkpoints/last at a checkpoint once it is saved
    if p.train.exists():  # a killed run's; lerobot-train refuses an existing folder
        shutil.rmtree(p.train)
    cmd = [
        str(bin_dir / "lerobot-train"),
        "--policy.type=crobo",
        f"--policy.encoder={encoder_arg(row.encoder)}",
        f"--policy.device={row.device}",
        "--policy.push_to_hub=false",
        f"--dataset.repo_id=crobo/{p.dataset.name}",
        f"--dataset.root={p.dataset}",
        f"--output_dir={p.train}",
        f"--steps={row.steps}",
        f"--batch_size={row.batch_size}",
        f"--log_freq={max(1, row.steps // 20)}",
        f"--save_freq={row.steps}",
        "--num_workers=0",
        "--wandb.enable=false",
    ]
    seconds = timed("train", cmd, p.train.parent / "logs" / "train.log", env, train_progress(row))
    write_seconds(p.train, seconds, cmd)


def train_progress(row: Row):
    units = {"": 1, "K": 1e3, "M": 1e6, "B": 1e9}

    def parse(line: str) -> tuple[float, float] | None:
        found = re.search(r"\bstep:([\d.]+)([KMB]?)\b", line)
        return (float(found[1]) * units[found[2]], float(row.steps)) if found else None

    return parse


def lerobot_eval(row: Row, p: Paths, bin_dir: Path, env: dict) -> None:
    if eval_info(p) is not None:
        return skipped("lerobot_eval", p.lerobot_eval)
    if p.lerobot_eval.exists():  # a killed run's videos
        shutil.rmtree(p.lerobot_eval)
    kind = "crobo_dmc" if row.suite == "dmc" else "crobo_kitchen"
    cmd = [
        str(bin_dir / "lerobot-eval"),
        f"--policy.path={p.pretrained}",
        f"--env.type={kind}",
        f"--env.task={row.task}",
        f"--env.image_size={row.size}",
        *([f"--env.camera={row.camera}"] if row.camera else []),
        f"--eval.n_episodes={row.episodes}",
        "--eval.batch_size=1",
        f"--seed={row.seed}",
        f"--output_dir={p.lerobot_eval}",  # in place: eval_info.json names its videos' paths
    ]
    log = p.lerobot_eval.parent / "logs" / "lerobot_eval.log"
    seconds = timed("lerobot_eval", cmd, log, env, eval_progress(row))
    if eval_info(p) is None:
        raise StageFailed(f"lerobot-eval wrote no complete {p.lerobot_eval / 'eval_info.json'}")
    write_seconds(p.lerobot_eval, seconds, cmd)


def eval_info(p: Paths) -> dict | None:
    """lerobot-eval's eval_info.json, written once at its end; None until it is complete."""
    try:
        info = json.loads((p.lerobot_eval / "eval_info.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return info if "overall" in info else None


def eval_progress(row: Row):
    """Episodes done from lerobot-eval's two bars: the batches (one episode each) and the steps
    of the current rollout."""
    state = {"episode": 0.0, "step": 0.0}

    def parse(line: str) -> tuple[float, float] | None:
        found = tqdm_progress(line)
        if found is None:
            return None
        if "eval batches" in line:
            state["episode"], state["step"] = found[0], 0.0
        elif "rollout" in line:
            state["step"] = found[0] / found[1]
        return state["episode"] + state["step"], float(row.episodes)

    return parse


def timed(stage: str, cmd: list[str], log: Path, env: dict, parse=None) -> float:
    """Run a stage's command; its wall time in seconds."""
    start = time.perf_counter()
    run_logged(stage, cmd, log, env, parse or tqdm_progress)
    return time.perf_counter() - start


def crobo_rollout(row: Row, p: Paths) -> list[dict]:
    """crobo's rollout of the checkpoint, saved after every episode (a kill loses one)."""
    from crobo.evaluation.lerobot.rollout import rollout

    if p.crobo_rollout.is_file():
        skipped("crobo_rollout", p.crobo_rollout)
        return json.loads(p.crobo_rollout.read_text())["episodes"]
    partial = p.crobo_rollout.with_name("crobo_rollout.partial.json")
    saved = json.loads(partial.read_text()) if partial.is_file() else {"episodes": [], "seconds": 0}
    seeds = [row.seed + i for i in range(row.episodes)]
    shown, start = Progress("crobo_rollout"), time.perf_counter()
    print(f"[crobo_rollout] {row.episodes} episodes from seed {row.seed}", flush=True)

    def save(episodes: list[dict]) -> None:
        seconds = saved["seconds"] + time.perf_counter() - start
        partial.write_text(json.dumps({"episodes": episodes, "seconds": seconds}) + "\n")
        shown.update(len(episodes), row.episodes)

    episodes = rollout(row.suite, row.task, row.size, p.pretrained, seeds, saved["episodes"], save)
    seconds = saved["seconds"] + time.perf_counter() - start
    p.crobo_rollout.write_text(json.dumps({"episodes": episodes, "seconds": seconds}) + "\n")
    partial.unlink(missing_ok=True)
    return episodes


def run_row(cache: Path, row: Row, env: dict | None = None) -> dict:
    """Every stage of one row that has no output yet, then its row.json and row.md."""
    row = check(row)
    bin_dir = require_lerobot()
    env = dict(os.environ if env is None else env)
    env.setdefault("MUJOCO_GL", "egl")
    p = paths(Path(cache), row)
    record_demos(row, p, env)
    export(row, p, env)
    train(row, p, bin_dir, env)
    lerobot_eval(row, p, bin_dir, env)
    crobo = crobo_rollout(row, p)
    info = eval_info(p)
    seeds = [row.seed + i for i in range(row.episodes)]
    result = report.compare(row.suite, report.lerobot_episodes(row.suite, info), crobo, seeds)
    out = {
        "spec": dataclasses.asdict(row),
        "paths": {k: str(v) for k, v in dataclasses.asdict(p).items()},
        "seconds": {
            "demos": read_seconds(p.demos),
            "export": read_seconds(p.dataset),
            "train": read_seconds(p.train),
            "lerobot_eval": read_seconds(p.lerobot_eval),
            "crobo_rollout": json.loads(p.crobo_rollout.read_text())["seconds"],
        },
        "lerobot_overall": info["overall"],
        "result": result,
    }
    p.row.write_text(json.dumps(out, indent=1) + "\n")
    p.row.with_suffix(".md").write_text(report.table([out]) + "\n")
    return out
