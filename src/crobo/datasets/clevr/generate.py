"""Simulate and render a CLEVR-style set: each video's physics, frames, mp4 and labels.

    from crobo.datasets.clevr.generate import generate
    from crobo.datasets.clevr.output import ClevrArgs
    root = generate("data/clevr", ClevrArgs(videos=24, frames=48, size=128, seed=0))

Video `i` depends only on (seed, i): its random draws come from `np.random.default_rng([seed, i])`,
so the output does not depend on the number of workers and an interrupted run resumes.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from fractions import Fraction
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

import av
import numpy as np
from tqdm import tqdm

from crobo.datasets.clevr import scene
from crobo.datasets.clevr.labels import LABELS_FORMAT, VERSION
from crobo.datasets.clevr.output import (
    ClevrArgs,
    entry_for,
    find_done,
    video_name,
    write_json,
    write_meta,
    write_preview,
)
from crobo.envs.gl import GL_HELP, load_mujoco
from crobo.errors import ConfigError, CroboError

if TYPE_CHECKING:
    import mujoco


def shadow_map_size(image_size: int) -> int:
    """Side of the shadow map: ~4 texels per image pixel across the arena is sharp enough, and a CPU
    renders a 4096 map (MuJoCo's default) several times slower than a 512 one."""
    return int(min(2048, max(256, 4 * image_size)))


def _open_writer(
    path: Path, size: int, fps: float
) -> tuple[av.container.OutputContainer, av.VideoStream]:
    container = av.open(str(path), mode="w", format="mp4")
    stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
    stream.width = stream.height = size
    stream.pix_fmt = "yuv420p"
    # No B-frames: with them x264 encoded the same frames differently from run to run (seen on
    # every later video of a process), and I/P-only streams are simpler to seek in.
    stream.options = {"crf": "18", "preset": "fast", "g": str(max(1, round(fps))), "bf": "0"}
    stream.codec_context.thread_count = 1  # one core per video; workers parallelise across videos
    stream.codec_context.time_base = Fraction(1) / stream.codec_context.framerate
    return container, stream


def _object_label(
    i: int,
    obj: scene.ObjectSpec,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pixel: np.ndarray,
    depth: float,
    covered: int,
    size: int,
) -> dict:
    body = model.body(f"body{i}").id
    dof = model.jnt_dofadr[model.joint(f"joint{i}").id]
    in_frame = bool(depth > 0 and 0 <= pixel[0] < size and 0 <= pixel[1] < size)
    return {
        "id": i,
        "shape": obj.shape,
        "color": obj.color,
        "material": obj.material,
        "size": obj.size,
        "radius": obj.radius,
        "position": [round(float(v), 5) for v in data.xpos[body]],
        "quaternion": [round(float(v), 5) for v in data.xquat[body]],
        "velocity": [
            round(float(v), 5) for v in data.qvel[dof : dof + 3]
        ],  # free joint: world frame
        "pixel": [round(float(v), 3) for v in pixel],
        "depth": round(float(depth), 5),
        "in_frame": in_frame,
        "visible_pixels": int(covered),
        "visible": bool(covered > 0),
    }


def _renderer(model: mujoco.MjModel, size: int) -> mujoco.Renderer:
    try:
        return load_mujoco().Renderer(model, size, size)
    except Exception as err:  # the GL back-end's own error types differ (EGL, OSMesa, GLFW)
        raise CroboError(
            "MuJoCo cannot open an offscreen renderer with "
            f"MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({type(err).__name__}: {err}). {GL_HELP}"
        ) from err


def render_video(args: ClevrArgs, index: int, out_dir: Path) -> dict:
    """Simulate and render video `index`; write its mp4 and labels; return its meta.json entry.

    The mp4 and the labels are written under temporary names and renamed, labels last, so a
    labels file on disk means its video is complete.
    """
    mujoco = load_mujoco()
    name = video_name(index)
    rng = np.random.default_rng([args.seed, index])
    objects = scene.sample_objects(rng, args.min_objects, args.max_objects)
    model = scene.build_model(objects, args.fps, shadow_map_size(args.size))
    data = mujoco.MjData(model)
    scene.set_initial_velocities(model, data, objects)
    mujoco.mj_forward(model, data)
    steps, _ = scene.physics_substeps(args.fps)
    K, extrinsics = scene.intrinsics(args.size, args.size), scene.world_to_camera()
    geoms = np.array([model.geom(f"obj{i}").id for i in range(len(objects))])
    bodies = np.array([model.body(f"body{i}").id for i in range(len(objects))])

    video_path = out_dir / "videos" / f"{name}.mp4"
    labels_path = out_dir / "labels" / f"{name}.json"
    tmp_video = video_path.with_suffix(".mp4.part")
    frames = []
    renderer = _renderer(model, args.size)
    try:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = args.shadows
        container, stream = _open_writer(tmp_video, args.size, args.fps)
        with container:
            for t in range(args.frames):
                if t:
                    mujoco.mj_step(model, data, nstep=steps)
                renderer.update_scene(data, scene.CAMERA_NAME)
                rgb = renderer.render()  # (S, S, 3) uint8
                frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
                frame.pts = t  # in the stream's time base, 1 / fps
                container.mux(stream.encode(frame))
                renderer.enable_segmentation_rendering()
                seg = renderer.render()  # (S, S, 2): object id, type
                renderer.disable_segmentation_rendering()
                is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
                covered = np.bincount(seg[..., 0][is_geom], minlength=model.ngeom)[geoms]  # (N,)
                pixels, depths = scene.project(data.xpos[bodies], K, extrinsics)  # (N, 2), (N,)
                frames.append(
                    {
                        "index": t,
                        "time": round(t / args.fps, 6),
                        "objects": [
                            _object_label(
                                i, obj, model, data, pixels[i], depths[i], covered[i], args.size
                            )
                            for i, obj in enumerate(objects)
                        ],
                    }
                )
            container.mux(stream.encode(None))
    except BaseException:
        tmp_video.unlink(missing_ok=True)
        raise
    finally:
        renderer.close()
    os.replace(tmp_video, video_path)
    labels = {
        "format": LABELS_FORMAT,
        "version": VERSION,
        "name": name,
        "seed": [args.seed, index],
        "fps": args.fps,
        "width": args.size,
        "height": args.size,
        "frames": frames,
    }
    write_json(labels_path, labels)
    return entry_for(index, len(objects), args)


def generate(
    out_dir: str | Path,
    args: ClevrArgs | None = None,
    workers: int = 1,
    force: bool = False,
    progress: bool = True,
) -> Path:
    """Generate (or reuse) a CLEVR-style set in out_dir and return out_dir.

    Args:
        out_dir: new or empty folder, or the folder of an earlier `generate` (same args: reused or
            resumed; other args: its files are replaced). Any other non-empty folder needs force.
        args: what the set is (number of videos, frames, size, seed, ...); None: the defaults.
        workers: processes rendering videos in parallel (1: in this process).
        force: write into a non-empty folder that is not a clevr output.
        progress: show a tqdm bar over videos.
    """
    args = args or ClevrArgs()
    args.check()
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1 (got {workers})")
    out = Path(out_dir)
    done, state = find_done(out, args, force)
    if state == "reuse":
        print(
            f"{out}: already holds this clevr set ({args.videos} videos x {args.frames} frames at "
            f"{args.size}px, seed {args.seed}); reusing it"
        )
        return out
    if state != "new":
        print(f"{out}: {state}")
    (out / "videos").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    entries = dict(done)
    write_meta(
        out, args, list(entries.values()), complete=False
    )  # marks the folder as ours at once
    todo = [i for i in range(args.videos) if i not in done]
    bar = tqdm(
        total=args.videos, initial=len(done), unit="video", desc="clevr", disable=not progress
    )
    start = time.perf_counter()
    if workers == 1 or len(todo) <= 1:
        results = (render_video(args, i, out) for i in todo)
        pool = None
    else:
        pool = ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), mp_context=get_context("spawn")
        )
        results = pool.map(render_video, [args] * len(todo), todo, [out] * len(todo))
    try:
        for count, entry in enumerate(results, 1):
            entries[int(entry["name"].split("_")[-1])] = entry
            write_meta(
                out, args, list(entries.values()), complete=False
            )  # an interrupted run resumes here
            bar.update(1)
            bar.set_postfix(
                rendering=f"{count * args.frames / (time.perf_counter() - start):.0f} frames/s"
            )
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    write_meta(out, args, list(entries.values()), complete=True)
    write_preview(out, [entries[i] for i in sorted(entries)])
    return out
