"""Reading kitchen demonstrations: crobo demo folders and R3M's original pickles.

    episodes = load_demos("demos/micro_open_left_cap2", count=25)
    episodes = load_demos(r3m_root, count=25, task="micro_open", camera="left_cap2")

R3M's release keeps a task's demos from a camera in
`<root>/final_paths_multiview_rb_200/<camera>/kitchen_<task>-v3.pickle`: a list of dicts with
`observations` (the first 9 = robot joint positions), `actions` (normalised, in R3M's action
scale, which the kitchen env uses), `rewards` and `images` (uint8 HxWx3). They are read with a
restricted unpickler (`pickles.load_paths`), so a pickle cannot run code here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from crobo.errors import DataError
from crobo.evaluation.bc.demos import INDEX, Episode, NpzDemo, first_entries, read_index
from crobo.evaluation.bc.pickles import load_paths

R3M_FOLDER = "final_paths_multiview_rb_200"
N_PROPRIO = 9


def load_npz(path: Path, entry: dict) -> Episode:
    """A crobo kitchen episode file with its index entry's seed and success flag."""
    episode = NpzDemo.open(path).load()
    if episode.proprio is None or episode.proprio.shape[1:] != (N_PROPRIO,):
        got = None if episode.proprio is None else episode.proprio.shape
        raise DataError(
            f"demonstration {path} needs proprio (T, {N_PROPRIO}), got {got}; record it with "
            "`crobo demos kitchen`"
        )
    episode.seed, episode.success = entry.get("seed"), entry.get("success")
    return episode


def r3m_pickle_path(root: Path, task: str, camera: str) -> Path:
    """Where R3M's demo release keeps a task's demos for a camera."""
    return Path(root) / R3M_FOLDER / camera / f"kitchen_{task}-v3.pickle"


def read_r3m_pickle(path: Path, count: int | None = None) -> list[Episode]:
    """Episodes from an R3M demo pickle: a list of dicts with `observations` (first 9 = the
    robot joint positions), `actions` (normalised, in R3M's action scale, which the kitchen
    env uses), `rewards`, `images`. Read with `pickles.load_pickle`, which admits only arrays
    and plain containers, so a pickle cannot run code here."""
    paths = load_paths(path, "R3M demonstration pickle", "R3M")
    if count is not None:
        if len(paths) < count:
            raise DataError(f"{path} holds {len(paths)} demonstrations, {count} are needed")
        paths = paths[:count]
    episodes = []
    for i, item in enumerate(paths):
        source = f"{path}[{i}]"
        try:
            obs = np.asarray(item["observations"], dtype=np.float32)
            episodes.append(
                Episode(
                    np.asarray(item["images"], dtype=np.uint8),
                    np.asarray(item["actions"], dtype=np.float32),
                    proprio=obs[:, :N_PROPRIO],
                    source=source,
                )
            )
        except (KeyError, TypeError, IndexError, ValueError) as err:
            raise DataError(
                f"{source}: an R3M path needs 'observations', 'actions' and 'images' ({err!r})"
            ) from err
    return episodes


def load_demos(
    path: Path, count: int | None = None, task: str | None = None, camera: str | None = None
) -> list[Episode]:
    """Demonstrations from a crobo demo folder, an R3M pickle file, or an R3M release root
    (then `task` and `camera` pick
    `<root>/final_paths_multiview_rb_200/<camera>/kitchen_<task>-v3.pickle`).
    `count` takes the first ones (R3M's protocol uses 25)."""
    path = Path(path)
    if path.is_file():
        return read_r3m_pickle(path, count)
    if (path / INDEX).exists():
        return [load_npz(path / e["file"], e) for e in first_entries(read_index(path), path, count)]
    if path.is_dir() and (path / R3M_FOLDER).is_dir():
        if task is None or camera is None:
            raise DataError(f"{path} is an R3M demo release: say which task and camera to read")
        return read_r3m_pickle(r3m_pickle_path(path, task, camera), count)
    raise DataError(
        f"no demonstrations at {path}: expected a crobo demo folder ({INDEX}), an R3M "
        f".pickle, or an R3M release root with {R3M_FOLDER}/"
    )
