"""A tiny stand-in for `crobo data clevr` output: flat discs and squares moving on grey, with
labels in the same documented layout (meta.json + labels/<name>.json + videos/<name>.mp4)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from crobo.datasets.clevr.scene import COLORS  # the generator's palette, not a copy

SHAPES = ("sphere", "cube", "cylinder")


def write_clevr_set(
    root: Path,
    videos: int = 8,
    frames: int = 12,
    size: int = 64,
    test: int = 2,
    seed: int = 0,
    palette: int = 8,
) -> Path:
    import av

    root = Path(root)
    (root / "videos").mkdir(parents=True, exist_ok=True)
    (root / "labels").mkdir(exist_ok=True)
    entries = []
    for i in range(videos):
        rng = np.random.default_rng([seed, i])
        n = int(rng.integers(2, 4))
        pos = rng.uniform(10, size - 10, (n, 2))
        vel = rng.uniform(-2.5, 2.5, (n, 2))
        colors = rng.choice(list(COLORS)[:palette], n, replace=False)
        shapes = rng.choice(SHAPES[:2], n)
        name = f"clevr_{i:05d}"
        label_frames = []
        with av.open(str(root / "videos" / f"{name}.mp4"), "w") as out:
            stream = out.add_stream("libx264", rate=12)
            stream.width = stream.height = size
            stream.pix_fmt = "yuv420p"
            stream.options = {"preset": "ultrafast", "crf": "12"}
            for t in range(frames):
                img = np.full((size, size, 3), 128, np.uint8)
                yy, xx = np.mgrid[0:size, 0:size] + 0.5
                objects = []
                for k in range(n):
                    x, y = pos[k]
                    if shapes[k] == "sphere":
                        cover = (xx - x) ** 2 + (yy - y) ** 2 <= 25
                    else:
                        cover = (abs(xx - x) <= 4.5) & (abs(yy - y) <= 4.5)
                    img[cover] = COLORS[colors[k]]
                    objects.append(
                        {
                            "id": k,
                            "shape": str(shapes[k]),
                            "color": str(colors[k]),
                            "material": "rubber",
                            "size": "small",
                            "radius": 0.35,
                            "position": [0.0, 0.0, 0.35],
                            "quaternion": [1.0, 0.0, 0.0, 0.0],
                            "velocity": [0.0, 0.0, 0.0],
                            "pixel": [float(x), float(y)],
                            "depth": 1.0,
                            "in_frame": True,
                            "visible": True,
                            "visible_pixels": int(cover.sum()),
                        }
                    )
                label_frames.append({"index": t, "time": t / 12, "objects": objects})
                out.mux(stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")))
                pos += vel
                bounce = (pos < 6) | (pos > size - 6)
                vel[bounce] *= -1
                pos = np.clip(pos, 6, size - 6)
            out.mux(stream.encode(None))
        (root / "labels" / f"{name}.json").write_text(
            json.dumps(
                {
                    "format": "crobo-clevr-labels",
                    "version": 1,
                    "name": name,
                    "fps": 12.0,
                    "width": size,
                    "height": size,
                    "frames": label_frames,
                }
            )
        )
        entries.append(
            {
                "name": name,
                "video": f"videos/{name}.mp4",
                "labels": f"labels/{name}.json",
                "split": "test" if i >= videos - test else "train",
                "frames": frames,
                "num_objects": n,
            }
        )
    meta = {
        "format": "crobo-clevr",
        "version": 1,
        "complete": True,
        "width": size,
        "height": size,
        "fps": 12.0,
        "vocabulary": {
            "shape": list(SHAPES),
            "color": list(COLORS),
            "material": ["rubber", "metal"],
            "size": ["small", "large"],
        },
        "split": {s: [e["name"] for e in entries if e["split"] == s] for s in ("train", "test")},
        "videos": entries,
    }
    (root / "meta.json").write_text(json.dumps(meta, indent=1))
    return root
