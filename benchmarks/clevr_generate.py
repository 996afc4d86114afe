"""How fast `crobo data clevr` renders and generates, with and without shadows.

    MUJOCO_GL=egl PYTHONPATH=src python benchmarks/clevr_generate.py \
        --videos 24 --frames 48 --size 128

Prints render-only frames/s for the RGB pass (shadows on / off, shadow map 1024 and 4096) and
the segmentation pass, then the wall and CPU time of whole runs of the generator (1 and 2 workers).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from crobo.datasets.clevr import scene
from crobo.datasets.clevr.generate import generate, shadow_map_size
from crobo.datasets.clevr.output import ClevrArgs


def render_fps(
    size: int, shadows: bool, shadow_size: int, segmentation: bool, frames: int = 60
) -> float:
    """Frames/s of one render pass over a moving 6-object scene."""
    objects = scene.sample_objects(np.random.default_rng(0), 6, 6)
    model = scene.build_model(objects, 12.0, shadow_size)
    data = mujoco.MjData(model)
    scene.set_initial_velocities(model, data, objects)
    renderer = mujoco.Renderer(model, size, size)
    try:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        if segmentation:
            renderer.enable_segmentation_rendering()
        renderer.update_scene(data, scene.CAMERA_NAME)
        renderer.render()  # warm-up
        start = time.perf_counter()
        for _ in range(frames):
            mujoco.mj_step(model, data, nstep=17)
            renderer.update_scene(data, scene.CAMERA_NAME)
            renderer.render()
        return frames / (time.perf_counter() - start)
    finally:
        renderer.close()


def _cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (the workers). On a
    shared machine this is the steadier figure: wall time there depends on the other jobs."""
    own, children = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=24)
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = parser.parse_args()

    print(f"render only, {a.size}x{a.size}, frames/s:")
    for shadows, shadow_size in (
        (True, 4096),
        (True, 1024),
        (True, shadow_map_size(a.size)),
        (False, 512),
    ):
        fps = render_fps(a.size, shadows, shadow_size, segmentation=False)
        print(f"  rgb, shadows {'on ' if shadows else 'off'} (map {shadow_size:4d}): {fps:7.1f}")
    print(
        "  segmentation pass:               "
        f"{render_fps(a.size, False, 512, segmentation=True):7.1f}"
    )

    total = a.videos * a.frames
    print(f"generator, {a.videos} videos x {a.frames} frames at {a.size}px ({total} frames):")
    for shadows in (True, False):
        for workers in a.workers:
            with tempfile.TemporaryDirectory() as tmp:
                cpu_before = _cpu_seconds()
                start = time.perf_counter()
                args = ClevrArgs(videos=a.videos, frames=a.frames, size=a.size, shadows=shadows)
                generate(Path(tmp) / "set", args, workers=workers, progress=False)
                wall = time.perf_counter() - start
                cpu = _cpu_seconds() - cpu_before
            print(
                f"  shadows {'on ' if shadows else 'off'}, {workers} worker(s): {wall:6.1f} s wall "
                f"({total / wall:6.1f} frames/s, including start-up), {cpu:6.1f} s CPU"
            )


if __name__ == "__main__":
    main()
