"""The pre-training loop, top to bottom: data, model, optimiser, then step / log / checkpoint.

crobo pretrain --config crobo_demo                            # one process (CPU or GPU)
torchrun --nproc_per_node=8 -m crobo pretrain --config crobo_vits16 data.path=/data/k400
crobo pretrain --resume runs/crobo                             # continue exactly

SIGTERM, SIGUSR1 or Ctrl-C finish the step in flight, checkpoint it and exit (crobo.training.stop).
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from crobo.config import PretrainConfig, dump_yaml, to_dict
from crobo.data.dataset import PretrainDataset, flatten_repeats
from crobo.data.device_views import FrameDataset, canvas_for, views_of
from crobo.data.sampler import MicroBatchSampler
from crobo.data.sources import build_source, worker_context
from crobo.data.torch_views import TorchViewSampler
from crobo.data.transforms import normalize_uint8
from crobo.data.views import ViewSampler
from crobo.errors import CroboError, RunStopped
from crobo.models.pretrain import PretrainModel
from crobo.models.recon_figure import save_reconstruction_figure
from crobo.precision import autocast, loss_scaler, resolve_precision, restore_scaler, scaler_state
from crobo.runs import last_checkpoint, make_pretrain_checkpoint, save_atomic
from crobo.training import distributed
from crobo.training.folder_lock import hold_run_folder
from crobo.training.logs import RunLog
from crobo.training.optim import build_optimizer, lr_at
from crobo.training.plan import make_plan
from crobo.training.stop import StopRequest, ignore_stop_signals


class TrainingDiverged(CroboError):
    """The loss became NaN or infinite."""


def pretrain_dataset(cfg: PretrainConfig, source) -> PretrainDataset | FrameDataset:
    """The dataset a run of `cfg` trains on, over `source` (build_source(cfg.data)); with
    data.crops device its samples are frames and boxes, cut by `to_device`."""
    sampler = TorchViewSampler if cfg.data.crops == "torch" else ViewSampler
    views = sampler(cfg.views, cfg.model.img_size)
    dataset = PretrainDataset(
        source, views, cfg.data.repeats, cfg.model.vit.num_patches, cfg.run.seed
    )
    if cfg.data.crops == "device":
        return FrameDataset(dataset, canvas_for(source))
    return dataset


def to_device(
    batch: dict[str, torch.Tensor], device: torch.device, cfg: PretrainConfig | None = None
) -> tuple[torch.Tensor, ...]:
    """uint8 (B, S, S, 3) views -> normalised (B, 3, S, S) on the device; noise (B, N). A batch
    of frames and boxes (data.crops device) has its views cut on the device first (`cfg`)."""
    nb = device.type == "cuda"
    batch = {k: v.to(device, non_blocking=nb) for k, v in batch.items()}
    if "frames" in batch:
        batch = views_of(batch, cfg.views, cfg.model.img_size)
    return normalize_uint8(batch["source"]), normalize_uint8(batch["target"]), batch["noise"]


def skipped_report(source, skipped: int) -> str:
    """What the run left out as broken: files the source excluded up front (an index, missing
    files) and the draws that hit a broken clip and were replaced while training."""
    inner = getattr(source, "source", source)  # RobustSource wraps what the index left out
    known = {k: v for k, v in getattr(inner, "summary", dict)().items() if k != "clips" and v}
    text = f"{skipped} draws hit a broken clip and were replaced"
    if skipped:
        text += " (each loader worker finds a broken file once, then never draws it again)"
    if known:
        text += "; left out before training: " + ", ".join(f"{n} {k}" for k, n in known.items())
    return text


@torch.no_grad()
def write_preview(
    model: PretrainModel,
    dataset: PretrainDataset,
    cfg: PretrainConfig,
    step: int,
    device,
    out: Path,
    precision: str,
) -> Path:
    """Reconstructions of the first clips' first view pairs (the same samples every time)."""
    n = min(4, len(dataset))
    samples = [dataset[(0, i)] for i in range(n)]
    batch = flatten_repeats(
        {k: torch.stack([s[k][0:1] for s in samples]) for k in samples[0] if k != "skipped"}
    )
    src, tgt, noise = to_device(batch, device, cfg)
    was_training = model.training
    model.eval()
    with autocast(device, precision):
        _, pred, mask = model(src, tgt, noise)
    model.train(was_training)
    path = out / "previews" / f"step_{step:07d}.png"
    save_reconstruction_figure(
        src,
        tgt,
        pred,
        mask,
        cfg.model.patch_size,
        cfg.model.norm_pix_loss,
        path,
        title=f"{cfg.method} step {step}",
    )
    (out / "reconstruction.png").write_bytes(path.read_bytes())
    return path


def train(cfg: PretrainConfig, resume: dict | None = None) -> Path:
    """Runs (or continues, given a loaded checkpoint) pre-training; returns the run folder.

    The main process holds the run folder's lock throughout (crobo.training.folder_lock)."""
    dist = distributed.setup(cfg.run.device)
    out = Path(cfg.run.out_dir)
    with hold_run_folder(out) if dist.is_main else contextlib.nullcontext(), StopRequest() as stop:
        return _train(cfg, resume, dist, out, stop)


def _train(
    cfg: PretrainConfig,
    resume: dict | None,
    dist: distributed.DistInfo,
    out: Path,
    stop: StopRequest,
) -> Path:
    precision, why = resolve_precision(cfg.run.precision, dist.device)
    if cfg.run.threads:
        torch.set_num_threads(cfg.run.threads)
    if dist.device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True

    # ---- data
    source = build_source(cfg.data)
    dataset = pretrain_dataset(cfg, source)
    run_plan = make_plan(cfg, len(dataset), dist.world_size)
    plan, total_steps, warmup_steps = run_plan.batch, run_plan.total_steps, run_plan.warmup_steps

    # ---- model and optimiser (same init on every rank; DDP also broadcasts it)
    torch.manual_seed(cfg.run.seed)
    model = PretrainModel(cfg.model).to(dist.device)
    optimizer = build_optimizer(model, cfg.optim)
    scaler = loss_scaler(dist.device, precision)  # resolved fp16 is CUDA only
    start_step = 0
    skipped_total = 0  # draws that hit a broken clip and were replaced, all ranks
    if resume is not None:
        model.load_state_dict(resume["model"])
        optimizer.load_state_dict(resume["optimizer"])
        start_step = int(resume["step"])
        skipped_total = int(resume.get("skipped_clips", 0))
        scaling = restore_scaler(scaler, resume.get("scaler"))
    net = (
        DistributedDataParallel(
            model, device_ids=[dist.local_rank] if dist.device.type == "cuda" else None
        )
        if dist.distributed
        else model
    )
    forward = torch.compile(net) if cfg.run.compile else net

    sampler = MicroBatchSampler(plan, cfg.run.seed, dist.rank, start_step, total_steps)
    workers = cfg.data.num_workers
    loader = DataLoader(
        dataset,
        batch_sampler=sampler,
        num_workers=workers,
        multiprocessing_context=worker_context(cfg.data),  # spawn: no inherited locks
        worker_init_fn=ignore_stop_signals if workers else None,  # the main process stops
        pin_memory=dist.device.type == "cuda",
        persistent_workers=False,
        prefetch_factor=4 if workers else None,
    )
    batches = iter(loader)

    log = RunLog(out, total_steps, enabled=dist.is_main, start_step=start_step)
    if dist.is_main:
        (out / "config.yaml").write_text(dump_yaml(cfg))
    log.info(
        f"{cfg.method}: {len(dataset)} clips, {total_steps} steps ({plan.steps_per_pass}/pass, "
        f"warm-up {warmup_steps}), {plan.clips_per_step} clips = {plan.pairs_per_step} view "
        f"pairs per step = {dist.world_size} proc x {plan.micro_batch} clips x "
        f"{plan.accum_steps} accum, {cfg.model.num_visible}/{cfg.model.vit.num_patches} target "
        f"patches visible, peak lr {cfg.optim.peak_lr:.3e}, device {dist.device}, "
        f"{precision} ({why})"
        + (f", resuming at step {start_step}" if resume is not None else "")
        + (f" ({scaling})" if resume is not None and scaling else "")
    )
    ckpt_path = last_checkpoint(out)

    def save(step: int) -> None:
        if not dist.is_main:
            return
        extra = {"total_steps": total_steps, "method": cfg.method, "skipped_clips": skipped_total}
        if (state := scaler_state(scaler)) is not None:
            extra["scaler"] = state  # fp16: the loss scale and its growth tracker
        ckpt = make_pretrain_checkpoint(
            model.state_dict(), optimizer.state_dict(), step, to_dict(cfg), extra
        )
        save_atomic(ckpt, ckpt_path)
        if cfg.run.keep_every and step % cfg.run.keep_every == 0:
            save_atomic(ckpt, out / "checkpoints" / f"step_{step:07d}.pt")

    # ---- the loop
    model.train()
    stop.arm()  # from here on a stop signal is answered by a checkpoint after the step
    for step in range(start_step, total_steps):
        lr = lr_at(step, cfg.optim.peak_lr, warmup_steps, total_steps, cfg.optim.min_lr)
        for group in optimizer.param_groups:
            group["lr"] = lr
        loss_sum = torch.zeros((), device=dist.device)
        skipped = torch.zeros((), device=dist.device)
        for micro in range(plan.accum_steps):
            batch = next(batches)
            skipped += batch["skipped"].sum().to(skipped)
            src, tgt, noise = to_device(flatten_repeats(batch), dist.device, cfg)
            sync = micro == plan.accum_steps - 1 or not dist.distributed
            with (
                contextlib.nullcontext() if sync else net.no_sync(),
                autocast(dist.device, precision),
            ):
                loss, _, _ = forward(src, tgt, noise)
                scaler.scale(loss / plan.accum_steps).backward()
            loss_sum += loss.detach().float() / plan.accum_steps
        # one reduction for all three: the mean loss, (x world size) the broken clips skipped,
        # and whether any rank was asked to stop (> 0), so every rank stops after this step
        asked = torch.tensor(float(stop.requested), device=dist.device)
        loss_mean, skipped_mean, asked_mean = distributed.all_reduce_mean(
            torch.stack([loss_sum, skipped, asked])
        )
        loss_value, stopping = loss_mean.item(), asked_mean.item() > 0
        skipped_total += round(skipped_mean.item() * dist.world_size)
        if not math.isfinite(loss_value):
            where = (
                f"the last good checkpoint {ckpt_path} is intact"
                if ckpt_path.exists()
                else "no checkpoint was written yet"
            )
            raise TrainingDiverged(
                f"loss became {loss_value} at step {step} (lr {lr:.3e}); {where}. "
                "Lower optim.base_lr or try run.precision=fp32, then --resume."
            )
        scaler.step(optimizer)
        scaler.update()
        optimizer.zero_grad(set_to_none=True)

        done = step + 1
        metrics = {"loss": loss_value, "lr": lr, "skipped_clips": skipped_total}
        if dist.device.type == "cuda":
            metrics["peak_mem_gb"] = torch.cuda.max_memory_allocated(dist.device) / 2**30
        log.step(
            done,
            metrics,
            plan.pairs_per_step,
            print_line=done % cfg.run.log_every == 0 or done == total_steps,
        )
        keep = cfg.run.keep_every and done % cfg.run.keep_every == 0
        if (done % cfg.run.ckpt_every == 0 or keep or stopping) and done < total_steps:
            save(done)
        if stopping and done < total_steps:
            message = (
                f"stopped by {stop.name} after step {done} of {total_steps}: {ckpt_path} holds "
                f"it; continue with `crobo pretrain --resume {out}`"
            )
            log.info(message)
            log.close()
            distributed.barrier()
            raise RunStopped(message, stop.signum)
        if (
            dist.is_main
            and cfg.run.preview_every
            and done % cfg.run.preview_every == 0
            and done < total_steps
        ):
            write_preview(model, dataset, cfg, done, dist.device, out, precision)

    save(total_steps)
    if dist.is_main:
        fig = write_preview(model, dataset, cfg, total_steps, dist.device, out, precision)
        log.info(f"done: {ckpt_path} and {fig}; {skipped_report(source, skipped_total)}")
    log.close()
    distributed.barrier()
    return out
