"""Pre-training step speed: pairs/s and its share of this machine's bf16 matmul rate, measured
in one run, and (with --real) a real `crobo pretrain` beside the bare step.

    python benchmarks/pretrain_step.py                                  # ViT-S/16 CroBo, batch 16
    python benchmarks/pretrain_step.py --preset crobo_cpu --batch 64    # the CPU study's recipe
    python benchmarks/pretrain_step.py --preset crobo_cpu --batch 64 --real DATA/videos --steps 8

For each precision: the median wall time of --steps training steps (forward, backward, fused
AdamW; synthetic views at the preset's resolution), after two warm-up steps. FLOPs per view pair
are counted twice: by torch.utils.flop_counter.FlopCounterMode on one step (what the kernels are
asked to do) and by crobo.models.flops (the analytic count). The matmul rate is a 2048^3 matmul
in the same process, measured before the steps and after each measurement (the median of all is
used), so a share is a ratio of figures taken minutes apart on the same cores.
--compile adds a torch.compile'd model (its compile time is printed). --real DIR also runs
`crobo pretrain --config PRESET` on DIR for --real-steps steps (data loading, logging,
checkpoints and previews included, workers and threads as the preset sets them) and prints its
pairs/s from metrics.jsonl (the first 10% of steps excluded) over the bare step's; --real-source
shards reads DIR as `crobo data prepare --format shards` output (data.source=shards), and
--real-set KEY=VALUE passes more overrides (e.g. data.crops=torch).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from _step import matmul_rate, measure

from crobo.config import load_config
from crobo.precision import resolve_precision

DTYPES = {"bf16": torch.bfloat16, "fp32": torch.float32}


def real_run(
    preset: str, data: str, steps: int, source: str = "video_folder", extra: tuple[str, ...] = ()
) -> float:
    """pairs/s of a real `crobo pretrain` (its own loader, logging and checkpoints) on `data`, a
    folder of videos or (source 'shards') of prepared shards."""
    cfg = load_config(preset)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        if source == "shards":
            from crobo.data.shards import ShardSource

            clips = len(ShardSource(data))
        else:
            clips = len(list(Path(data).rglob("*.mp4")))
        pairs = cfg.optim.global_batch * cfg.data.repeats
        epochs = steps * cfg.optim.global_batch * cfg.data.repeats / clips
        cmd = [sys.executable, "-m", "crobo", "pretrain", "--config", preset,
               f"data.source={source}", f"data.path={data}", f"run.out_dir={out}",
               f"optim.epochs={epochs}", "optim.warmup_epochs=0", *extra]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    skip = max(1, len(rows) // 10)
    (t0, s0), (t1, s1) = (
        (rows[skip]["time"], rows[skip]["step"]),
        (rows[-1]["time"], rows[-1]["step"]),
    )
    return (s1 - s0) * pairs / (t1 - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="crobo_vits16")
    parser.add_argument("--batch", type=int, default=16, help="view pairs per step")
    parser.add_argument("--steps", type=int, default=6, help="timed steps (median)")
    parser.add_argument("--precisions", nargs="+", default=["bf16", "fp32"])
    parser.add_argument("--compile", action="store_true", help="also a torch.compile'd model")
    parser.add_argument("--real", metavar="VIDEOS", help="also a real crobo pretrain on these")
    parser.add_argument("--real-steps", type=int, default=60)
    parser.add_argument("--real-source", default="video_folder", choices=("video_folder", "shards"))
    parser.add_argument("--real-set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads (default: the preset's run.threads, else torch's)",
    )
    args = parser.parse_args()
    threads = args.threads if args.threads is not None else load_config(args.preset).run.threads
    if threads:
        torch.set_num_threads(threads)  # the real run sets the same
    auto = resolve_precision(load_config(args.preset).run.precision, torch.device("cpu"))
    precisions = list(dict.fromkeys(args.precisions + ([auto[0]] if args.real else [])))
    # only the precisions measured: a 2048^3 bf16 matmul on a CPU without native bf16 (no AMX,
    # no AVX512-BF16) is emulated and takes minutes, for a rate no row would use
    rates = {p: [matmul_rate(DTYPES[p])] for p in precisions}
    cfg = load_config(args.preset).model
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; {args.preset}: ViT-"
        f"{cfg.size} /{cfg.patch_size} at {cfg.img_size} px, {cfg.num_visible}/"
        f"{cfg.vit.num_patches} visible, decoder {cfg.decoder_dim}x{cfg.decoder_depth}, batch "
        f"{args.batch} pairs"
    )
    print(f"the preset's run.precision here: {auto[0]} ({auto[1]})")
    rows = []
    for precision in precisions:
        for comp in (False, True) if args.compile else (False,):
            r = measure(args.preset, args.batch, args.steps, precision, comp)
            rows.append((precision, comp, r))
            # the rate again after every measurement: on shared cores it moves by tens of %
            rates[precision].append(matmul_rate(DTYPES[precision]))
    rate = {k: statistics.median(v) for k, v in rates.items()}
    for k, v in rates.items():
        print(
            f"matmul 2048^3 {k}: {' / '.join(f'{x / 1e9:.0f}' for x in v)} GFLOP/s (before, then"
            f" after each measurement; median {rate[k] / 1e9:.0f})"
        )
    print(
        f"{'precision':<16}{'pairs/s':>9}{'GFLOP/pair':>22}{'share of matmul':>24}{'1st step':>10}"
    )
    print(f"{'':<16}{'':>9}{'counted / analytic':>22}{'counted / analytic':>24}{'s':>10}")
    bare = None
    for precision, comp, r in rows:
        label = precision + (" compiled" if comp else "")
        counted = r["counted"] or next(x["counted"] for p, c, x in rows if p == precision and not c)
        shares = [r["pairs_s"] * f / rate[precision] for f in (counted, r["analytic"])]
        print(
            f"{label:<16}{r['pairs_s']:9.2f}{counted / 1e9:12.2f} / {r['analytic'] / 1e9:6.2f}"
            f"{shares[0]:14.1%} / {shares[1]:6.1%}{r['first_step_s']:10.1f}"
        )
        if precision == auto[0] and not comp:
            bare = r["pairs_s"]
    if args.real:
        real = real_run(
            args.preset, args.real, args.real_steps, args.real_source, tuple(args.real_set)
        )
        print(f"real crobo pretrain: {real:.2f} pairs/s = {real / bare:.0%} of the bare step")


if __name__ == "__main__":
    main()
