"""The family study: the paper's orderings measured by crobo's own runs, on 2 CPU cores.

    python benchmarks/family_study.py                  # the whole study, resumable (hours)
    python benchmarks/family_study.py --toy --work /tmp/study --results /tmp/study/out  # minutes

Every method of the family (benchmarks/study_plan.py scales each paper preset onto the CPU
recipe `crobo_cpu`) is pre-trained on the same CLEVR-style videos with the same budget, for
several seeds, and each run is measured by the same instruments:
- `crobo eval probe` (ridge and MLP probes on [CLS], 95% intervals over test videos) with its
  controls: a supervised ceiling of the recipe's architecture, a random ViT floor, raw pixels;
- the context gain of the run's decoder (`crobo eval recon`: own source [CLS] vs another clip's);
- curvature of [CLS] trajectories on held-out CLEVR videos and on a real clip (iscc-samples);
- quick behaviour cloning on reacher/easy and sdoor_open (left camera) beside the state ceiling
  and a random ViT.
Each stage writes its own folder under --work and is skipped when its result is there, so the
command can be stopped and started again. It ends by writing --results/family_study.json and
docs/STUDY.md (tables with mean and 95% interval over seeds, figures).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


REPO = Path(__file__).resolve().parents[1]
METRICS = ("positions_r2", "grid_colour_acc", "count_acc", "motion_r2")


@dataclass(frozen=True)
class Scale:
    """Sizes of everything the study makes: the real study and a toy one for CI."""

    pre_videos: int = 3000
    pre_frames: int = 12
    probe_videos: int = 4000
    probe_frames: int = 8
    curve_videos: int = 40
    curve_frames: int = 24
    size: int = 128
    seeds: int = 3
    mask_seeds: int = 2
    max_gap: int = 6
    overrides: tuple[str, ...] = ()
    probe_max_videos: int = 0
    ceiling_epochs: int | None = None
    bc_args: tuple[str, ...] = ("--budget", "quick")
    bc_demos: int = 10
    iscc_frames: int = 50


TOY = Scale(
    pre_videos=6, pre_frames=6, probe_videos=8, probe_frames=4, curve_videos=2, curve_frames=6,
    size=32, seeds=1, mask_seeds=1, max_gap=2, probe_max_videos=0, ceiling_epochs=1,
    overrides=("model.img_size=32", "model.patch_size=8", "model.decoder_dim=32",
               "model.decoder_depth=1", "model.decoder_heads=2", "optim.global_batch=2",
               "optim.micro_batch=2", "optim.epochs=2", "optim.warmup_epochs=1",
               "data.num_workers=0", "run.precision=fp32", "run.log_every=1"),
    bc_args=("--budget", "quick", "--epochs", "1", "--steps", "20", "--rollouts", "1",
             "--max-demos", "2", "--seeds", "0", "--workers", "0"),
    bc_demos=2, iscc_frames=6,
)  # fmt: skip


@dataclass
class Progress:
    """A line per finished stage: what, how long, how many left, ETA from the mean stage time."""

    total: int
    done: int = 0
    seconds: list[float] = field(default_factory=list)
    start: float = field(default_factory=time.perf_counter)

    def stage(self, name: str, seconds: float | None) -> None:
        self.done += 1
        if seconds is not None:
            self.seconds.append(seconds)
        mean = sum(self.seconds) / len(self.seconds) if self.seconds else 0.0
        eta = mean * (self.total - self.done)
        took = "reused" if seconds is None else f"{seconds / 60:.1f} min"
        print(
            f"[study {self.done}/{self.total}] {name}: {took} | elapsed "
            f"{(time.perf_counter() - self.start) / 3600:.2f} h | ETA {eta / 3600:.2f} h",
            flush=True,
        )


def stage(progress: Progress, name: str, done_file: Path, work) -> dict:
    """Run `work()` unless `done_file` exists; either way return the JSON it holds."""
    if done_file.exists():
        progress.stage(name, None)
    else:
        start = time.perf_counter()
        work()
        if not done_file.exists():
            raise RuntimeError(f"stage {name} finished without writing {done_file}")
        progress.stage(name, time.perf_counter() - start)
    return json.loads(done_file.read_text())
