"""Run in .venv-lerobot (it imports lerobot): `crobo demos export` of demo folders with
LeRobot's own writer and with crobo's, each dataset loaded with `LeRobotDataset(repo_id,
root=...)` and compared frame by frame with the demo files. Driven by test_lerobot_export.py; by
hand:

    .venv-lerobot/bin/python tests/integrations/lerobot_export_check.py --out /tmp/exports \
        --name sdoor demos/sdoor_left demos/sdoor_right

Prints one JSON line last: per writer, what LeRobotDataset reports and the largest differences.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def compare(root: Path, repo_id: str, folders: list[Path]) -> dict:
    """LeRobotDataset's view of an exported dataset beside the demos it was made from."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from crobo.evaluation.bc.demo_source import open_demos

    ds = LeRobotDataset(repo_id, root=root)
    demos = open_demos(folders)
    worst = {"action": 0.0, "observation.state": 0.0, "next.reward": 0.0, "pixels": 0.0}
    index, tasks, frame_indices, timestamps = 0, set(), [], []
    for e, (frames, columns) in enumerate(demos.episodes()):
        for t in range(len(columns["action"])):
            item = ds[index]
            assert int(item["episode_index"]) == e, (index, int(item["episode_index"]), e)
            frame_indices.append(int(item["frame_index"]))
            timestamps.append(float(item["timestamp"]))
            tasks.add(item["task"])
            for key, values in columns.items():
                got = item[key].numpy().reshape(-1)
                name = key if key in worst else "observation.state"
                worst[name] = max(worst[name], float(np.abs(got - values[t]).max()))
            for key, f in frames.items():
                image = item[key].numpy()  # (3, H, W) float in [0, 1]
                want = f[t].transpose(2, 0, 1) / 255.0
                worst["pixels"] = max(worst["pixels"], float(np.abs(image - want).mean()))
            index += 1
    stats = ds.meta.stats
    actions = np.concatenate([c["action"] for _, c in demos.episodes()])
    return {
        "episodes": ds.num_episodes,
        "frames": len(ds),
        "fps": ds.fps,
        "features": sorted(ds.features),
        "camera_keys": sorted(ds.meta.camera_keys),
        "tasks": sorted(tasks),
        "frame_index_ok": frame_indices
        == [t for n in ds.meta.episodes["length"] for t in range(n)],
        "timestamps_ok": bool(np.allclose(timestamps, np.array(frame_indices) / ds.fps, atol=1e-6)),
        "max_abs_diff": worst,  # pixels: the largest per-frame mean |decoded - demo| in [0, 1]
        "stats_action_mean_diff": float(np.abs(stats["action"]["mean"] - actions.mean(0)).max()),
        "stats_keys": sorted(stats),
        "layout": layout(root),
    }


def layout(root: Path) -> dict:
    """What must not differ between the two writers: the files, the frame table's column
    types, the episode table's columns, the statistics' shapes, the features' dtypes/shapes."""
    import pyarrow.parquet as pq

    info = json.loads((root / "meta" / "info.json").read_text())
    stats = json.loads((root / "meta" / "stats.json").read_text())
    data = pq.read_schema(root / "data" / "chunk-000" / "file-000.parquet")
    episodes = pq.read_schema(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return {
        "files": sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()),
        "data": {name: str(data.field(name).type) for name in data.names},
        "episodes": sorted(episodes.names),
        "stats": {k: {s: np.shape(v) for s, v in st.items()} for k, st in stats.items()},
        "features": {k: [ft["dtype"], ft["shape"]] for k, ft in info["features"].items()},
        "info": sorted(info),
    }


def main(argv: list[str] | None = None) -> int:
    from crobo.evaluation.bc.demo_export import export

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True, help="a folder for the two exports")
    p.add_argument("--name", default="ds")
    args = p.parse_args(argv)
    out = {}
    for writer in ("lerobot", "crobo"):
        root = args.out / f"{args.name}_{writer}"
        start = time.perf_counter()
        done = export(args.folders, root, repo_id=f"crobo-test/{root.name}", writer=writer)
        seconds = time.perf_counter() - start
        out[writer] = compare(root, done["repo_id"], args.folders) | {
            "root": str(root),
            "export_s": round(seconds, 1),
            "writer": done["writer"],
        }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
