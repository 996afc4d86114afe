"""Parts 4 and 5 of benchmarks/gpu_check.py: a real `crobo pretrain` fed by the shard loader
with the crops cut on the device, and one step under torchrun.

Part 4 makes its own clips (H.264 files of a textured scene panning, with a moving square),
prepares them with `crobo data prepare --format shards`, and runs `crobo pretrain` of the first
step preset for a timed window, then stops it with SIGTERM (the loop checkpoints and exits 143).
Its pairs/s come from the run's own metrics.jsonl (step times, the first steps left out); the
loader's CPU share from /proc: the CPU seconds of the run's child processes (its loader
workers) over the window, against the machine's cores.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from gpu_check_parts import Context

ROOT = Path(__file__).resolve().parent.parent
TICKS = os.sysconf("SC_CLK_TCK")


def write_clip(path: Path, frames: int, size: tuple[int, int], seed: int) -> None:
    """An H.264 clip: a textured scene panning right, a bright square crossing it."""
    import av

    W, H = size
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (H // 16 + 2, (W + 4 * frames) // 16 + 2, 3)).astype(np.uint8)
    scene = np.kron(coarse, np.ones((16, 16, 1), np.uint8))  # (H', W', 3) blocks
    scene = np.clip(scene + rng.normal(0, 10, scene.shape), 0, 255).astype(np.uint8)
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        stream.options = {"preset": "ultrafast", "crf": "23"}
        for t in range(frames):
            frame = scene[:H, 4 * t : 4 * t + W].copy()  # (H, W, 3), a 4-pixel pan per frame
            x, y = (seed * 7 + 6 * t) % (W - 24), (seed * 5 + 3 * t) % (H - 24)
            frame[y : y + 24, x : x + 24] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def make_clips(folder: Path, clips: int, frames: int, size: tuple[int, int], workers: int):
    folder.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max(1, min(workers, clips))) as pool:
        jobs = [
            pool.submit(write_clip, folder / f"clip{c:04d}.mp4", frames, size, c)
            for c in range(clips)
        ]
        for job in jobs:
            job.result()


def cpu_seconds(pid: int) -> tuple[float, float]:
    """(CPU seconds of `pid` itself, of its live child processes), from /proc."""

    def stat(p: int) -> list[str]:
        text = Path(f"/proc/{p}/stat").read_text()
        return text[text.rindex(")") + 2 :].split()  # fields from the state on

    def seconds(fields: list[str]) -> float:
        return (int(fields[11]) + int(fields[12])) / TICKS  # utime, stime

    own, children = seconds(stat(pid)), 0.0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = stat(int(entry.name))
        except (OSError, ValueError):
            continue  # gone meanwhile
        if int(fields[1]) == pid:  # its parent is the run
            children += seconds(fields)
    return own, children


def read_metrics(path: Path) -> list[dict]:
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip().endswith("}")]


def python_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src"), str(ROOT / "benchmarks"), env.get("PYTHONPATH", "")]
    )
    env["PYTHONUNBUFFERED"] = "1"
    return env


def pipeline(ctx: Context) -> None:
    from crobo.config import load_config

    rec, sz = ctx.record, ctx.sizes
    preset = sz.step_presets[0]
    cfg = load_config(preset)
    work = ctx.out / "pipeline"
    t = time.time()
    make_clips(work / "clips", sz.clips, sz.clip_frames, sz.clip_size, sz.workers)
    rec.set("clips", {"count": sz.clips, "frames": sz.clip_frames, "size": sz.clip_size,
                      "seconds": time.time() - t})  # fmt: skip
    t = time.time()
    short = 224 if not ctx.smoke else sz.clip_size[1]
    prepare = [sys.executable, "-m", "crobo", "data", "prepare", str(work / "clips"),
               str(work / "shards"), "--format", "shards", "--short-side", str(short),
               "--workers", str(sz.workers)]  # fmt: skip
    done = subprocess.run(prepare, env=python_env(), capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"crobo data prepare exited {done.returncode}: {done.stderr[-800:]}")
    rec.set("prepare_seconds", time.time() - t)

    micro = cfg.optim.micro_batch
    pairs_per_step = micro * cfg.data.repeats
    run_dir = work / "run"
    command = [sys.executable, "-m", "crobo", "pretrain", "--config", preset,
               "data.source=shards", f"data.path={work / 'shards'}",
               f"data.num_workers={sz.workers}", "data.crops=device",
               f"optim.global_batch={micro}", "optim.epochs=100000", "optim.warmup_epochs=0",
               f"run.out_dir={run_dir}", "run.log_every=5", "run.ckpt_every=1000000",
               "run.preview_every=0"]  # fmt: skip
    rec.set("command", " ".join(command[2:]))
    log = open(work / "pretrain.log", "w")
    proc = subprocess.Popen(command, env=python_env(), stdout=log, stderr=subprocess.STDOUT)
    metrics_path = run_dir / "metrics.jsonl"
    start = None  # (metrics record, cpu seconds) at the window's start
    try:
        while proc.poll() is None:
            time.sleep(0.5)
            rows = read_metrics(metrics_path)
            if start is None and len(rows) >= 3:  # the first steps (cuDNN, allocator) left out
                start = (rows[-1], cpu_seconds(proc.pid), time.time())
                rec.set("window_start_step", rows[-1]["step"])
            window_over = start is not None and time.time() - start[2] >= sz.train_seconds
            if window_over or rec.left() < 12:
                break
        if proc.poll() is not None:
            raise RuntimeError(f"crobo pretrain exited {proc.returncode} early: {tail(work)}")
        if start is None:
            rec.set("stopped", f"no third step within the share ({rec.left():.0f} s left)")
            return
        end_cpu, end_wall = cpu_seconds(proc.pid), time.time()
        end = read_metrics(metrics_path)[-1]
        proc.send_signal(signal.SIGTERM)  # the loop checkpoints the step in flight and exits
        code = proc.wait(timeout=max(5.0, rec.left() - 2))
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    first, (own0, kids0), wall0 = start
    wall = end_wall - wall0
    steps_done = end["step"] - first["step"]
    rate = steps_done * pairs_per_step / (end["time"] - first["time"]) if steps_done else 0.0
    cores = os.cpu_count() or 1
    rec.set(
        "result",
        {
            "preset": preset,
            "workers": sz.workers,
            "crops": "device",
            "pairs_per_step": pairs_per_step,
            "steps_timed": steps_done,
            "window_s": wall,
            "pairs_s": rate,
            "loader_cpu_cores": (end_cpu[1] - kids0) / wall,
            "loader_cpu_share": (end_cpu[1] - kids0) / wall / cores,
            "main_cpu_cores": (end_cpu[0] - own0) / wall,
            "cores": cores,
            "exit_code": code,
            "precision": run_precision(work),
            "checkpoint": (run_dir / "checkpoints" / "last.pt").exists(),
        },
    )


def run_precision(work: Path) -> str | None:
    """The precision the run's first log line names ("device cuda:0, bf16 (auto: ...)")."""
    found = re.search(r", device \S+, (bf16|fp16|fp32) \(", (work / "pretrain.log").read_text())
    return found.group(1) if found else None


def tail(work: Path, chars: int = 800) -> str:
    path = work / "pretrain.log"
    return path.read_text()[-chars:] if path.exists() else ""


def torchrun(ctx: Context) -> None:
    """One step of the correctness batch under `torchrun --nproc_per_node=1` (NCCL on a GPU,
    gloo on a CPU), its loss against the same batch without DDP in the worker and part 2's."""
    rec, sz = ctx.record, ctx.sizes
    out = ctx.out / "torchrun.json"
    backend = "nccl" if ctx.device.type == "cuda" else "gloo"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc_per_node=1", str(ROOT / "benchmarks" / "gpu_check_ddp.py"),
               "--preset", sz.correctness_preset, "--pairs", str(sz.correctness_pairs),
               "--device", ctx.device.type, "--backend", backend, "--json", str(out)]  # fmt: skip
    rec.set("command", " ".join(command[1:]))
    done = subprocess.run(
        command, env=python_env(), capture_output=True, text=True, timeout=max(5, rec.left() - 2)
    )
    if done.returncode:
        raise RuntimeError(f"torchrun exited {done.returncode}: {done.stderr[-800:]}")
    result = json.loads(out.read_text())
    rec.set("result", result)
    part2 = ctx.out / "correctness.json"
    if part2.exists():
        runs = json.loads(part2.read_text()).get("runs", [])
        ref = next((r["loss"] for r in runs if r["precision"] == "fp32"), None)
        if ref is not None:
            rel = abs(result["ddp_loss"] - ref) / abs(ref)
            rec.set("against_part2", {"loss": ref, "rel": rel, "ok": rel <= 1e-6})
