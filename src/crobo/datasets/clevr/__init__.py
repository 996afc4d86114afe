"""CLEVR-style videos rendered with MuJoCo, with per-frame object labels (`crobo data clevr`).

Spheres, cubes and cylinders in CLEVR's colours and materials slide, roll and bounce on a gray
floor, seen by a camera looking slightly down, like CLEVR. Nothing is downloaded.

    from crobo.datasets.clevr.generate import generate
    from crobo.datasets.clevr.labels import list_videos, load_labels
    from crobo.datasets.clevr.output import ClevrArgs
    root = generate("data/clevr", ClevrArgs(videos=24, frames=48, size=128, seed=0))
    for entry in list_videos(root, split="test"):
        labels = load_labels(entry.labels)  # VideoLabels: frames -> objects -> pixel, position

Modules: `scene` (objects, MJCF model, camera), `generate` (physics, rendering, the set),
`output` (names, split, meta.json, reuse or resume of a folder), `labels` (the file format and
its one reader), `command` (`crobo data clevr`).
"""
