"""`crobo demos export`: crobo's expert demonstrations as a LeRobot v3.0 dataset.

    crobo demos export demos/sdoor_left demos/sdoor_right --out datasets/sdoor_open
    crobo demos export demos/reacher_easy --out datasets/reacher_easy --repo-id me/reacher_easy

A separate verb, not a `--format` flag of the recorders: recording is slow, resumable and one
camera per kitchen folder, while an export reads finished folders (several cameras into one
dataset), runs no simulator and can be repeated with other options. What the dataset holds is
in `crobo.evaluation.bc.demo_source`.

The writer is LeRobot's own (`LeRobotDataset.create`, `add_frame`, `save_episode`, `finalize`)
where lerobot is importable, else crobo's (`crobo.data.lerobot_writer.V3Writer`, the same
v3.0 layout: AV1 at crf 30 and a keyframe every 2 frames, LeRobot's defaults); `--writer`
picks one. Either writes into a hidden sibling of `--out` that is renamed into place once the
dataset is complete, so an interrupted export leaves no dataset at `--out` (and the one that
was there, with `--force`, untouched). A hidden sibling left by a killed export (`kill -9`, a
power cut: no `finally` ran) is removed by the next export to the same `--out`, once the process
named in it is gone.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path

from crobo.data.files import process_alive
from crobo.data.lerobot_writer import V3Writer
from crobo.errors import ConfigError
from crobo.evaluation.bc.demo_source import DemoSet, open_demos

WRITERS = ("auto", "lerobot", "crobo")
OWNER = "owner.pid"  # in a staging folder: the pid of the export writing it


def pick_writer(name: str) -> str:
    """`auto`: LeRobot's writer when lerobot is importable, else crobo's."""
    if name not in WRITERS:
        raise ConfigError(f"--writer {name!r} is not one of {', '.join(WRITERS)}")
    has_lerobot = importlib.util.find_spec("lerobot") is not None
    if name == "lerobot" and not has_lerobot:
        raise ConfigError(
            "--writer lerobot needs lerobot: pip install 'lerobot==0.6.1' (or bash "
            "scripts/setup_lerobot_env.sh), or use --writer crobo"
        )
    if name == "auto":
        return "lerobot" if has_lerobot else "crobo"
    return name


def write_crobo(root: Path, demos: DemoSet) -> None:
    with V3Writer(
        root, demos.fps, demos.cameras, demos.vectors, demos.description, demos.robot_type
    ) as out:
        for frames, columns in demos.episodes():
            out.add_episode(frames, columns)


def write_lerobot(root: Path, demos: DemoSet, repo_id: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        key: {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]}
        for key, (h, w) in demos.cameras.items()
    }
    for key, ft in demos.vectors.items():
        names = list(ft.names) if ft.names else None
        features[key] = {"dtype": "float32", "shape": (ft.size,), "names": names}
    dataset = LeRobotDataset.create(
        repo_id, demos.fps, features, root=root, robot_type=demos.robot_type, use_videos=True
    )
    for frames, columns in demos.episodes():
        for t in range(len(next(iter(frames.values())))):
            frame = {key: f[t] for key, f in frames.items()}  # (H, W, 3) uint8
            frame |= {key: c[t].astype("float32") for key, c in columns.items()}  # (D,)
            dataset.add_frame(frame | {"task": demos.description})
        dataset.save_episode()
    dataset.finalize()


def check_out(out: Path, force: bool) -> None:
    """Refuse a non-empty --out unless --force, and even then anything but a LeRobot dataset
    (a folder given by mistake is never deleted)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; name a folder for the dataset")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not force:
        raise ConfigError(
            f"--out {out} is not empty; pass --force to replace the dataset there (it is "
            "replaced only once the new one is complete)"
        )
    if not (out / "meta" / "info.json").is_file():
        raise ConfigError(
            f"--out {out} is not empty and is not a LeRobot dataset (no meta/info.json); "
            "--force replaces only a dataset: remove the folder yourself or pick another --out"
        )


def export(
    folders: list[Path],
    out: Path,
    repo_id: str | None = None,
    count: int | None = None,
    force: bool = False,
    writer: str = "auto",
    with_state: bool = False,
) -> dict:
    """Write the demo folders as a LeRobot v3.0 dataset at `out`; returns a summary."""
    out = Path(out)
    check_out(out, force)
    writer = pick_writer(writer)
    demos = open_demos([Path(f) for f in folders], count, with_state)
    repo_id = repo_id or f"crobo/{out.name}"
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(out)
    staging = Path(tempfile.mkdtemp(prefix=staging_prefix(out), dir=out.parent))
    (staging / OWNER).write_text(str(os.getpid()))
    try:
        root = staging / "dataset"  # LeRobot's create wants a folder that does not exist
        if writer == "lerobot":
            write_lerobot(root, demos, repo_id)
        else:
            write_crobo(root, demos)
        replaced = staging / "replaced"
        if out.exists():
            out.rename(replaced)  # an empty folder, or the dataset --force replaces
        try:
            root.rename(out)
        except OSError:
            if replaced.exists():  # put the old dataset back before the staging folder goes
                replaced.rename(out)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {
        "out": str(out),
        "writer": writer,
        "repo_id": repo_id,
        "task": demos.description,
        "episodes": len(demos),
        "fps": demos.fps,
        "features": [*demos.cameras, *demos.vectors],
    }


def staging_prefix(out: Path) -> str:
    return f".{out.name}.partial-"


def sweep_stale(out: Path) -> list[Path]:
    """Remove the staging folders of exports to `out` whose process is gone; returns them."""
    gone = []
    for folder in out.parent.glob(glob.escape(staging_prefix(out)) + "*"):
        try:
            pid = int((folder / OWNER).read_text())
        except (OSError, ValueError):
            pid = None  # written before owner.pid existed, or killed before writing it
        if folder.is_dir() and (pid is None or not process_alive(pid)):
            shutil.rmtree(folder, ignore_errors=True)
            gone.append(folder)
    return gone


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="crobo demos export",
        description="Write crobo demo folders (crobo demos dmc|kitchen) as a LeRobot v3.0 "
        "dataset: one video per camera (kitchen: observation.images.<camera>; DMC: "
        "observation.image), observation.state (kitchen: the 9 joint positions), action, "
        "next.reward, the task string and the fps, with the keys the lerobot_env_crobo plugin "
        "gives a policy. It loads with LeRobotDataset(repo_id, root=OUT) and with crobo's "
        "data.source: lerobot.",
        epilog="example: crobo demos export demos/sdoor_left demos/sdoor_right --out "
        "datasets/sdoor_open (see docs/lerobot.md)",
    )
    p.add_argument(
        "folders", nargs="+", type=Path,
        help="demo folders: one DMC folder, or one kitchen folder per camera (same task, "
        "settings and seeds)",
    )  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help="the dataset's folder (LeRobot root)")
    p.add_argument(
        "--repo-id", default=None, help="LeRobot repo id (default crobo/<name of --out>)"
    )
    p.add_argument("--episodes", type=int, default=None, help="export the first N (default all)")
    p.add_argument(
        "--force", action="store_true", help="replace the LeRobot dataset already at --out"
    )
    p.add_argument(
        "--writer", choices=WRITERS, default="auto",
        help="lerobot: LeRobotDataset's own writer; crobo: crobo.data.lerobot_writer; auto "
        "(default): lerobot when it is installed",
    )  # fmt: skip
    p.add_argument(
        "--with-state", action="store_true",
        help="DMC: also write the expert's state as observation.state (crobo_dmc gives "
        "policies pixels only, so lerobot-eval cannot score a policy trained on it)",
    )  # fmt: skip
    args = p.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    done = export(
        args.folders, args.out, args.repo_id, args.episodes, args.force, args.writer,
        args.with_state,
    )  # fmt: skip
    print(
        f"{done['episodes']} episodes of '{done['task']}' at {done['fps']} fps in {done['out']} "
        f"(LeRobot v3.0, {done['writer']}'s writer; {', '.join(done['features'])})"
    )
    return 0


__all__ = ["export", "check_out", "pick_writer", "main"]
