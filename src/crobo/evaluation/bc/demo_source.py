"""crobo demo folders (`crobo demos dmc|kitchen`) seen as the frames and columns of a LeRobot
dataset, for `crobo demos export`.

    demos = open_demos([Path("demos/sdoor_left"), Path("demos/sdoor_right")])
    demos.cameras   # {"observation.images.left_cap2": (256, 256), ...}
    for frames, columns in demos.episodes(): ...   # {key: (T, H, W, 3)}, {key: (T, D)}

The keys are those the env plugin (plugins/lerobot_env_crobo) hands a LeRobot policy, so a
policy trained on an export is scored by `lerobot-eval` without renaming anything:

- Franka Kitchen: `observation.images.<camera>` per folder (a kitchen folder holds one camera;
  folders of the same task, settings and seeds are merged, and their actions and joint
  positions must agree), `observation.state` the 9 joint positions, `action` (9,) in [-1, 1],
  `next.reward` 1 on a step where the task is solved (the plugin's reward); 12 fps (R3M's
  0.08 s control step is 12.5 Hz, LeRobot's fps is an integer; the plugin's `crobo_kitchen` fps).
- DMC: `observation.image` (camera 0; `crobo_dmc` gives one frame, not a dict), `action`,
  `next.reward` (summed over the action repeat); fps 1 / (control timestep x action repeat), as
  the plugin's videos (25 for reacher and finger at repeat 2, 20 walker, 50 cheetah). The
  expert's state is written as `observation.state` only when asked (`with_state`):
  CortexBench's DMC policies see no state and `crobo_dmc` gives none, so a policy trained on it
  cannot be scored by `lerobot-eval` there.

Frame t is the view before action t, as in the demo files and in LeRobot's datasets.
"""

from __future__ import annotations

import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crobo.data.lerobot_writer import VectorFeature
from crobo.errors import ConfigError, DataError
from crobo.evaluation.bc.demos import Episode, NpzDemo, first_entries, read_index
from crobo.evaluation.bc.kitchen_files import N_PROPRIO, load_npz

KITCHEN_FPS = 12
KITCHEN_FRAME_SKIP = 40  # the fps above holds for R3M's 40 x 2 ms control step only
KITCHEN_JOINTS = tuple(f"arm_joint_{i}" for i in range(1, 8)) + ("finger_1", "finger_2")
SUITES = ("kitchen", "dmc")


@dataclass
class DemoSet:
    """Demo folders opened for export: what the dataset holds and where each camera comes from.

    `entries[f]` are the index entries of folder `f` in export order; `folders` and `cameras`
    are in the same order (one folder per camera).
    """

    suite: str
    task: str
    description: str  # LeRobot's task string, the env plugin's task_description
    fps: int
    robot_type: str
    folders: list[Path]
    cameras: dict[str, tuple[int, int]]  # video key -> (H, W)
    vectors: dict[str, VectorFeature]
    entries: list[list[dict]]

    def __len__(self) -> int:
        return len(self.entries[0])

    def _load(self, folder: Path, entry: dict) -> Episode:
        if self.suite == "kitchen":
            return load_npz(folder / entry["file"], entry)
        return NpzDemo.open(folder / entry["file"]).load()

    def episodes(self) -> Iterator[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]:
        """Per episode, ({video key: (T, H, W, 3) uint8}, {column: (T, D) float32}); one
        episode is in memory at a time."""
        for i in range(len(self)):
            loaded = [self._load(f, e[i]) for f, e in zip(self.folders, self.entries)]
            first = loaded[0]
            for other in loaded[1:]:
                for name in ("actions", "proprio"):
                    if not np.array_equal(getattr(first, name), getattr(other, name)):
                        raise DataError(
                            f"{other.source} and {first.source} (seed {first.seed}) differ in "
                            f"their {name}: two cameras' folders must hold the same episodes"
                        )
            frames = dict(zip(self.cameras, (e.frames for e in loaded)))
            columns = {"action": first.actions}
            if self.suite == "kitchen":
                columns["observation.state"] = first.proprio
                if first.solved is not None:
                    columns["next.reward"] = first.solved.astype(np.float32)[:, None]
            else:
                if "observation.state" in self.vectors:
                    if first.states is None:
                        raise DataError(f"{first.source} holds no states (asked for the state)")
                    columns["observation.state"] = first.states
                if first.rewards is not None:
                    columns["next.reward"] = first.rewards.astype(np.float32)[:, None]
            yield frames, {k: columns[k] for k in self.vectors}


def _index(folder: Path) -> dict:
    if not folder.is_dir():
        raise DataError(
            f"demo folder {folder} does not exist; record one with `crobo demos dmc|kitchen "
            f"... --out {folder}`"
        )
    index = read_index(folder)
    if index.get("suite") not in SUITES:
        raise DataError(
            f"{folder / 'index.json'}: suite {index.get('suite')!r} is not one of "
            f"{', '.join(SUITES)}"
        )
    return index


def _dmc_fps(task: str, action_repeat: int) -> int:
    """Decisions per second of a DMC task (the plugin's render_fps): loads the task, no render."""
    from crobo.envs.dmc import DMCEnv

    try:
        with DMCEnv(task, action_repeat=action_repeat, render=False) as env:
            return round(1 / env.decision_seconds)
    except ModuleNotFoundError as err:
        raise ConfigError(
            f"exporting DMC demos reads the task's control timestep from {err.name}: pip "
            "install 'crobo[sim]'"
        ) from err


def _shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """The shapes of an episode file's arrays other than the frames (which are not decoded)."""
    try:
        with np.load(path) as z:
            return {k: z[k].shape for k in z.files if k != "frames"}
    except (OSError, ValueError, zipfile.BadZipFile, zlib.error, EOFError) as err:
        raise DataError(
            f"cannot read demonstration {path} ({err}); delete it and record it again"
        ) from err


def open_demos(folders: list[Path], count: int | None = None, with_state: bool = False) -> DemoSet:
    """Check demo folders and describe the dataset they make (nothing is written).

    Args:
        folders: one DMC folder, or one kitchen folder per camera (same task and settings).
        count: export the first `count` episodes (all when None).
        with_state: DMC: also write the expert's state as observation.state.
    """
    if not folders:
        raise ConfigError("name at least one demo folder")
    indexes = [_index(Path(f)) for f in folders]
    folders = [Path(f) for f in folders]
    first = indexes[0]
    suite, task = first["suite"], first["task"]
    for folder, index in zip(folders[1:], indexes[1:]):
        theirs = {k: index.get(k) for k in ("suite", "task", "settings")}
        mine = {k: first.get(k) for k in ("suite", "task", "settings")}
        if theirs != mine:
            raise DataError(
                f"{folder} holds {theirs}, {folders[0]} holds {mine}: the folders of one "
                "dataset must hold the same task recorded with the same settings"
            )
    if suite == "dmc" and len(folders) > 1:
        raise ConfigError("a DMC demo folder is the dataset's one camera: name one folder")
    if suite == "kitchen" and with_state:
        raise ConfigError("--with-state is for DMC: kitchen datasets always hold the joints")
    if count is None:
        sizes = {len(i["episodes"]) for i in indexes}
        if len(sizes) > 1:
            raise DataError(
                f"the folders hold {sorted(sizes)} episodes; pass --episodes N to export the "
                "first N of each"
            )
    entries = [first_entries(i, f, count) for i, f in zip(indexes, folders)]
    if not entries[0]:
        raise DataError(f"{folders[0]} lists no episodes; record some with `crobo demos ...`")
    for folder, listed in zip(folders, entries):
        if [e.get("seed") for e in listed] != [e.get("seed") for e in entries[0]]:
            raise DataError(
                f"{folder} and {folders[0]} hold episodes of different seeds; record both "
                "cameras from the same --seed"
            )
        for e in listed:
            if not (folder / e["file"]).is_file():
                raise DataError(
                    f"demonstration file {folder / e['file']} is missing; record it again "
                    "with `crobo demos ...`"
                )
    size = int(first["settings"]["size"])
    shapes = _shapes(folders[0] / entries[0][0]["file"])
    if len(shapes.get("actions", ())) != 2:
        raise DataError(f"{folders[0] / entries[0][0]['file']} holds no (T, A) actions")
    vectors = {"action": VectorFeature(shapes["actions"][1])}
    if suite == "kitchen":
        if first["settings"].get("frame_skip") != KITCHEN_FRAME_SKIP:
            raise DataError(
                f"{folders[0]} was recorded with frame_skip {first['settings'].get('frame_skip')}"
                f"; the export knows R3M's {KITCHEN_FRAME_SKIP} (12 fps)"
            )
        from crobo.envs.kitchen.tasks import get_task

        cameras = [i.get("camera") for i in indexes]
        if len(set(cameras)) != len(cameras):
            raise DataError(f"two folders hold the same camera ({cameras}); name each once")
        vectors = {
            "observation.state": VectorFeature(N_PROPRIO, KITCHEN_JOINTS),
            "action": VectorFeature(N_PROPRIO, KITCHEN_JOINTS),
        }
        if "solved" in shapes:
            vectors["next.reward"] = VectorFeature(1)
        return DemoSet(
            suite, task, get_task(task).description, KITCHEN_FPS, "franka",
            folders, {f"observation.images.{c}": (size, size) for c in cameras}, vectors, entries,
        )  # fmt: skip
    if with_state:
        if "states" not in shapes:
            raise DataError(
                f"{folders[0] / entries[0][0]['file']} holds no states for --with-state"
            )
        vectors = {"observation.state": VectorFeature(shapes["states"][1]), **vectors}
    if "rewards" in shapes:
        vectors["next.reward"] = VectorFeature(1)
    fps = _dmc_fps(task, int(first["settings"]["action_repeat"]))
    return DemoSet(
        suite, task, task, fps, task.split("/")[0],
        folders, {"observation.image": (size, size)}, vectors, entries,
    )  # fmt: skip
