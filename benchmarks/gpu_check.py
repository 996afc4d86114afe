"""Every GPU question crobo has, answered in one call: `bash benchmarks/gpu_check.sh`.

    bash benchmarks/gpu_check.sh                       # on a GPU: <= 6 minutes, all five parts
    bash benchmarks/gpu_check.sh --parts env steps     # a subset
    bash benchmarks/gpu_check.sh --smoke               # a CPU, tiny sizes: every code path, seconds

Parts, in order of value, each in a process of its own with a share of the time budget (it stops
at its share and says so; one that fails or runs out of memory is recorded and the rest go on):
  env          GPU, memory, driver / CUDA / torch / cuDNN / NCCL, bf16 and TF32, a measured dense
               bf16 matmul (the anchor beside the datasheet's peak)
  correctness  crobo_vits16's loss and gradients on one fixed batch on the device (fp32, TF32,
               bf16 autocast) against the CPU in fp32, tolerances stated; data.crops device on
               the device against Pillow on the CPU
  steps        ViT-S/16, B/16, L/16 CroBo steps at the presets' micro-batch in bf16: pairs/s,
               model FLOP/s, MFU against the datasheet and the measured matmul, peak memory
               beside gpu_memory_estimate.py's count; fp16 with GradScaler; the largest
               micro-batch that fits (doubling); torch.compile
  pipeline     clips made and prepared to shards here, a real `crobo pretrain` of crobo_vits16
               with data.crops device and one loader worker per core for a minute: pairs/s
               against the bare step, the loader's CPU share
  torchrun     `torchrun --nproc_per_node=1` over NCCL: one step, the same loss as correctness
It writes gpu_check.json and gpu_check.md into --out (default $OUT where set, else
runs/gpu_check) and prints the markdown table's path last.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

import torch
from gpu_check_report import write_report

HERE = Path(__file__).resolve().parent
# seconds per part on a GPU; they add up to 350 of the 6 minutes (360 s), the rest for start-up
GPU_SHARES: dict[str, float] = {
    "env": 20,
    "correctness": 40,
    "steps": 150,
    "pipeline": 100,
    "torchrun": 40,
}
SMOKE_SHARES: dict[str, float] = {
    "env": 15,
    "correctness": 20,
    "steps": 30,
    "pipeline": 45,
    "torchrun": 30,
}
KILL_GRACE_S = 3.0  # past its share a part's processes are killed


def run_part(name: str, args: argparse.Namespace) -> int:
    """In the part's own process: measure, writing <out>/<name>.json as it goes."""
    from gpu_check_correctness import correctness
    from gpu_check_parts import GPU_SIZES, SMOKE_SIZES, Context, Record, environment, steps
    from gpu_check_pipeline import pipeline, torchrun

    parts = {
        "env": environment,
        "correctness": correctness,
        "steps": steps,
        "pipeline": pipeline,
        "torchrun": torchrun,
    }
    out = Path(args.out)
    record = Record(out / f"{name}.json", args.deadline)
    device = torch.device("cpu" if args.smoke else "cuda")
    ctx = Context(device, SMOKE_SIZES if args.smoke else GPU_SIZES, args.smoke, out, record)
    record.set("started", time.time())
    try:
        parts[name](ctx)
    except Exception as err:  # recorded for the table; the other parts go on
        oom = isinstance(err, torch.OutOfMemoryError)
        record.set("error", f"{type(err).__name__}: {str(err).strip()[:1500]}")
        record.set("oom", oom)
        record.set("traceback", traceback.format_exc()[-3000:])
        return 1
    record.set("finished", time.time())
    return 0


def launch(name: str, share: float, args: argparse.Namespace) -> dict:
    """Runs one part in a new process session; kills it (and its children) past its share."""
    out = Path(args.out)
    (out / f"{name}.json").unlink(missing_ok=True)
    t = time.time()
    command = [sys.executable, str(HERE / "gpu_check.py"), "--part", name, "--out", str(out)]
    command += ["--deadline", f"{t + share:.3f}"] + (["--smoke"] if args.smoke else [])
    log = open(out / f"{name}.log", "w")
    proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        code = proc.wait(timeout=share + KILL_GRACE_S)
        stopped = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        code, stopped = proc.wait(), True
    finally:
        log.close()
    try:  # whatever was left running in its session (loader workers of a real run)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    path = out / f"{name}.json"
    result = json.loads(path.read_text()) if path.exists() else {}
    seconds = time.time() - t
    if stopped:
        status = f"stopped at its share ({share:.0f} s); kept what it measured"
    elif code == 0 and "stopped" in result:
        status = f"stopped at its share ({share:.0f} s): {result['stopped']}"
    elif code == 0:
        status = "ok"
    elif result.get("oom"):
        status = "out of memory: " + result.get("error", "")[:160]
    else:
        last = (out / f"{name}.log").read_text().strip().splitlines()[-1:] or ["no output"]
        status = "failed: " + result.get("error", last[0])[:300]
    return {"status": status, "seconds": round(seconds, 2), "share_s": share, "result": result}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help="CPU, tiny sizes: every code path")
    p.add_argument("--parts", nargs="+", choices=list(GPU_SHARES), default=list(GPU_SHARES))
    p.add_argument(
        "--budget",
        type=float,
        help="seconds for all parts, shared out as the default shares are (default: 350 on a "
        "GPU, 140 with --smoke)",
    )
    p.add_argument(
        "--share",
        action="append",
        default=[],
        metavar="PART=SECONDS",
        help="one part's share, replacing the budget's (repeatable)",
    )
    p.add_argument("--out", default=os.environ.get("OUT") or "runs/gpu_check")
    p.add_argument("--part", help=argparse.SUPPRESS)  # internal: run one part in this process
    p.add_argument("--deadline", type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.part:
        return run_part(args.part, args)
    if not args.smoke and not torch.cuda.is_available():
        print(
            f"gpu_check: no CUDA device is visible (torch {torch.__version__}, CUDA build "
            f"{torch.version.cuda or 'none'}); --smoke runs its code paths on the CPU",
            file=sys.stderr,
        )
        return 2
    defaults = SMOKE_SHARES if args.smoke else GPU_SHARES
    scale = args.budget / sum(defaults.values()) if args.budget else 1.0
    shares = {k: v * scale for k, v in defaults.items()}
    for item in args.share:
        name, _, seconds = item.partition("=")
        if name not in shares or not seconds.replace(".", "", 1).isdigit():
            p.error(f"--share {item}: want PART=SECONDS, PART one of {', '.join(shares)}")
        shares[name] = float(seconds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"gpu_check: writing to {out.resolve()}", flush=True)
    report = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "smoke": args.smoke,
        "budget_s": round(sum(shares[k] for k in args.parts), 1),
        "shares_s": {k: round(v, 1) for k, v in shares.items()},
        "parts": {},
    }
    t0 = time.time()
    for name in shares:
        if name not in args.parts:
            report["parts"][name] = {"status": "not run (--parts)", "seconds": 0.0}
            continue
        print(f"gpu_check: {name} (share {shares[name]:.0f} s) ...", flush=True)
        report["parts"][name] = part = launch(name, shares[name], args)
        print(f"gpu_check: {name}: {part['status']} in {part['seconds']:.1f} s", flush=True)
    report["seconds"] = round(time.time() - t0, 2)
    (out / "gpu_check.json").write_text(json.dumps(report, indent=1, default=str))
    md = write_report(report, out / "gpu_check.md")
    print(md.read_text())
    print(md.resolve())
    run = [v["status"] for k, v in report["parts"].items() if k in args.parts]
    return 0 if all(status == "ok" for status in run) else 1


if __name__ == "__main__":
    sys.exit(main())
