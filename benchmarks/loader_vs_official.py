"""View pairs per second per loader core: the official CroBo loader's recipe, crobo's mp4 path
and the prepared shard format, side by side on the same clips in one run (issue 31).

    PYTHONPATH=src python benchmarks/loader_vs_official.py            # a few minutes
    PYTHONPATH=src python benchmarks/loader_vs_official.py --quick    # seconds (the test)

One process, one torch thread, one codec thread: every figure is pairs per second of this
process's CPU time, i.e. per loader core. The clips are made here at the official size (short
side 224, as KoreanChirs/CroBo make_224scale.py leaves them), 10 s at 25 fps, in two contents:
`textured` (synthetic, a multi-scale texture panning under moving squares, 296x224 as a
340x256 Kinetics file becomes) and `real` (the iscc-samples footage, 176x144 scaled up to
272x224), each encoded twice: x264's defaults (a keyframe every 250 frames, as the official
script's ffmpeg call leaves them) and crobo's `--keyint 16`. Rows, all with repeats 2 at 224 px:

  official    pretraining/util/kinetics_mfmae.py restated: decord VideoReader (one thread), one
              random frame per repeat, CroBoCrop (RandomResizedCrop params, crop then resize
              bicubic with PIL, the local crop from the resized global view, one shared flip),
              ToTensor and Normalize, stacked (float32 leaves the loader)
  crobo mp4   crobo's own PretrainDataset (crobo_vits16's views, Pillow crops: data.crops pil)
              over the video files (uint8 leaves the loader)
  shards      the same dataset over `crobo data prepare --format shards` of the long-GOP clips
  shards, torch crops   the same, data.crops torch (torch's uint8 resize, within 2 grey levels)
  shards, device crops  data.crops device: the loader's part alone (frames read and decoded,
              boxes drawn, frames padded); the crops are cut on the training device

Each micro-batch of 8 clips goes through torch's default_collate, as in a loader worker.
Rows alternate in rounds (a neighbour's burst hits all) and the median round is kept. Then the
disk cost per clip and the preparation time, and the cores one H100 needs per encoder size: the
analytic FLOPs per view pair (crobo.models.flops, forward and backward) at 40% of the H100's
989 TFLOP/s dense bf16 peak. That is arithmetic, not a measurement: no GPU has run
benchmarks/gpu_pretrain.py yet.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import torch
from PIL import Image
from torch.utils.data import default_collate

from crobo.config import load_config
from crobo.data.files import list_files
from crobo.data.prepare import EncodeSettings, encode, output_size
from crobo.data.sampler import BatchPlan, MicroBatchSampler
from crobo.data.shard_writer import ShardSettings, prepare_shards
from crobo.data.sources import DataConfig, build_source
from crobo.data.video import VIDEO_EXTENSIONS
from crobo.models.flops import pretrain_step_flops
from crobo.training.loop import pretrain_dataset

H100_BF16_DENSE = 989e12  # FLOP/s, the H100 SXM's dense bf16 peak
MFU = 0.40
PRESETS = ("crobo_vits16", "crobo_vitb16", "crobo_vitl16")
CROPS = {"torch": "torch crops", "device": "device crops (loader part)"}
K400_CLIPS = 240_000  # Kinetics-400 train, about
FPS = 25


# ---- clips ------------------------------------------------------------------------------------
def textured_frames(n: int, seed: int, size=(296, 224)):
    """A multi-scale random texture panning right and down, with four moving squares."""
    rng = np.random.default_rng(seed)
    w, h = size
    big = np.zeros((h + n, w + 2 * n, 3), np.float32)
    for scale in (1, 2, 4, 8, 16):
        small = rng.normal(0, 1, (big.shape[0] // scale + 1, big.shape[1] // scale + 1, 3))
        big += np.kron(small, np.ones((scale, scale, 1)))[: big.shape[0], : big.shape[1]] * 12
    big = np.clip(big + 128, 0, 255).astype(np.uint8)
    boxes = rng.integers(0, 160, (4, 2))
    for t in range(n):
        frame = big[t // 2 : t // 2 + h, 2 * t : 2 * t + w].copy()
        for k, (y, x) in enumerate(boxes):
            y, x = (y + 3 * t * (k + 1)) % (h - 40), (x + 2 * t) % (w - 40)
            frame[y : y + 40, x : x + 40] = (60 * k, 255 - 60 * k, 128)
        yield frame


def real_frames(n: int, clip: int):
    import iscc_samples

    real = Path(iscc_samples.__file__).parent / "files" / "video" / "demo.mp4"
    w, h = output_size(176, 144, 224)
    with av.open(str(real)) as container:
        frames = [
            f.reformat(w, h, "rgb24", interpolation="BICUBIC").to_ndarray()
            for f in container.decode(video=0)
        ]
    for t in range(n):
        yield frames[(clip * 240 + t) % len(frames)]


def write_mp4(path: Path, frames) -> None:
    """x264's defaults (preset medium, crf 23, keyint 250), as an ffmpeg call without options."""
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=FPS)
        for i, image in enumerate(frames):
            if i == 0:
                stream.height, stream.width = image.shape[:2]
                stream.pix_fmt = "yuv420p"
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            frame.pts, frame.time_base = i, Fraction(1, FPS)
            out.mux(stream.encode(frame))
        out.mux(stream.encode())


def make_clips(root: Path, content: str, clips: int, seconds: float) -> dict[str, Path]:
    """{long_gop, keyint16, shards} folders of the same clips; the shards from the long-GOP files,
    with the preparation's CPU seconds and bytes."""
    n = int(seconds * FPS)
    raw, k16 = root / content / "long_gop", root / content / "keyint16"
    raw.mkdir(parents=True)
    k16.mkdir(parents=True)
    for c in range(clips):
        frames = textured_frames(n, c) if content == "textured" else real_frames(n, c)
        write_mp4(raw / f"clip{c}.mp4", frames)
        encode(raw / f"clip{c}.mp4", k16 / f"clip{c}.mp4", EncodeSettings(keyint=16))
    source = build_source(DataConfig(source="video_folder", path=str(raw))).source
    cpu = time.process_time()
    prepare_shards(source, raw, root / content / "shards", ShardSettings(), 1, progress=False)
    prep = (time.process_time() - cpu) / clips
    return {"long_gop": raw, "keyint16": k16, "shards": root / content / "shards", "prep": prep}


def folder_bytes(folder: Path, pattern: str) -> int:
    return sum(p.stat().st_size for p in folder.glob(pattern))


def frame_access(folder: Path, seconds: float) -> dict[str, float]:
    """Microseconds of CPU to fetch one random stored frame's bytes (no decoding): crobo's
    pread at the index's offset; tarfile's extractfile with its member list already loaded; and
    a whole clip's members read in order, as a sequential tar reader (webdataset) must do to use
    one random frame of a clip, per frame used (2 of the clip's frames used per clip read)."""
    import tarfile

    from crobo.data.shards import ShardSource

    source = ShardSource(folder)
    clip = source.clips[0]
    path = folder / source.shards[clip["shard"]]
    table = np.load(folder / "crobo-shards-frames.npy")
    rng = np.random.default_rng(0)
    out = {}
    with open(path, "rb") as handle, tarfile.open(path) as tar:
        members = [m for m in tar.getmembers() if m.name.startswith("000000/")]

        def pread():
            offset, length = table[clip["first"] + int(rng.integers(clip["frames"]))].tolist()
            os.pread(handle.fileno(), length, offset)

        def extract():
            tar.extractfile(members[int(rng.integers(len(members)))]).read()

        def sequential():
            with tarfile.open(path, mode="r|") as stream:  # a stream, as a shard reader reads
                for member in stream:
                    if member.name.startswith("000000/"):
                        stream.extractfile(member).read()
                    elif member.name.startswith("000001/"):
                        break

        for name, fn, per in (
            ("pread", pread, 1),
            ("tarfile", extract, 1),
            ("clip", sequential, 2),
        ):
            cpu, n = time.process_time(), 0
            while time.process_time() - cpu < seconds:
                fn()
                n += per
            out[name] = (time.process_time() - cpu) / n * 1e6
    return out


# ---- the official loader, restated ------------------------------------------------------------
MEAN = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
STD = torch.tensor([0.229, 0.224, 0.225])[:, None, None]


def rrc_params(img: Image.Image, scale, ratio) -> tuple[int, int, int, int]:
    """torchvision's RandomResizedCrop.get_params, drawn with torch's generator as it does."""
    width, height = img.size
    area = height * width
    log_ratio = torch.log(torch.tensor(ratio))
    for _ in range(10):
        target_area = area * torch.empty(1).uniform_(scale[0], scale[1]).item()
        aspect = math.exp(torch.empty(1).uniform_(log_ratio[0], log_ratio[1]).item())
        w = int(round(math.sqrt(target_area * aspect)))
        h = int(round(math.sqrt(target_area / aspect)))
        if 0 < w <= width and 0 < h <= height:
            i = torch.randint(0, height - h + 1, size=(1,)).item()
            j = torch.randint(0, width - w + 1, size=(1,)).item()
            return i, j, h, w
    in_ratio = width / height
    if in_ratio < min(ratio):
        w, h = width, int(round(width / min(ratio)))
    elif in_ratio > max(ratio):
        h, w = height, int(round(height * max(ratio)))
    else:
        w, h = width, height
    return (height - h) // 2, (width - w) // 2, h, w


def resized_crop(img: Image.Image, i: int, j: int, h: int, w: int) -> Image.Image:
    """torchvision.transforms.functional.resized_crop on a PIL image: crop, then resize."""
    return img.crop((j, i, j + w, i + h)).resize((224, 224), Image.BICUBIC)


def to_tensor_normalize(img: Image.Image) -> torch.Tensor:
    """ToTensor (HWC uint8 -> CHW float / 255) then Normalize (a new tensor)."""
    x = torch.from_numpy(np.array(img, np.uint8, copy=True)).view(224, 224, 3)
    x = x.permute(2, 0, 1).contiguous().to(torch.float32).div(255)
    return x.sub(MEAN).div(STD)


class OfficialDataset:
    """KineticsDataset.__getitem__ of kinetics_mfmae.py, over a list of files."""

    def __init__(self, paths: list[str], repeats: int = 2) -> None:
        self.paths, self.repeats = paths, repeats

    def __getitem__(self, key: tuple[int, int]):
        import decord

        vr = decord.VideoReader(self.paths[key[1]], num_threads=1, ctx=decord.cpu(0))
        views = []
        for _ in range(self.repeats):
            frame = vr[random.randint(0, len(vr) - 1)].asnumpy()
            img = Image.fromarray(frame)
            g = resized_crop(img, *rrc_params(img, (0.5, 1.0), (3 / 4, 4 / 3)))
            local = resized_crop(g, *rrc_params(g, (0.3, 0.6), (3 / 4, 4 / 3)))
            if random.random() < 0.5:
                flip = Image.FLIP_LEFT_RIGHT
                g, local = g.transpose(flip), local.transpose(flip)
            views.append(torch.stack([to_tensor_normalize(g), to_tensor_normalize(local)]))
        return torch.stack(views), 0  # (R, 2, 3, 224, 224)


# ---- measuring --------------------------------------------------------------------------------
class Row:
    def __init__(self, label: str, clips: str, dataset, num_clips: int, collate=default_collate):
        self.label, self.clips, self.dataset, self.collate = label, clips, dataset, collate
        self.batch = min(8, num_clips)
        plan = BatchPlan(num_clips, repeats=2, global_batch=self.batch, micro_batch=self.batch)
        self.keys = iter(MicroBatchSampler(plan, 0, 0, 0, 10**9))
        self.rates: list[float] = []
        self.wall: list[float] = []

    def run(self, seconds: float) -> None:
        cpu0, wall0, pairs = time.process_time(), time.perf_counter(), 0
        while time.process_time() - cpu0 < seconds:
            self.collate([self.dataset[k] for k in next(self.keys)])
            pairs += 2 * self.batch  # clips x 2 repeats
        self.rates.append(pairs / (time.process_time() - cpu0))
        self.wall.append(pairs / (time.perf_counter() - wall0))

    @property
    def rate(self) -> float:
        return statistics.median(self.rates)


def crobo_dataset(folder: Path, kind: str, crops: str = "pil"):
    """crobo's dataset as `crobo pretrain --config crobo_vits16` builds it (data.crops device:
    the loader's part alone, frames and boxes)."""
    overrides = [f"data.source={kind}", f"data.path={folder}", f"data.crops={crops}"]
    cfg = load_config("crobo_vits16", overrides)
    return pretrain_dataset(cfg, build_source(cfg.data))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=int, default=8, help="clips per content")
    parser.add_argument("--clip-seconds", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=24.0, help="CPU seconds per row")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--contents", nargs="+", default=["textured", "real"])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for the test")
    args = parser.parse_args()
    if args.quick:
        args.clips, args.clip_seconds, args.seconds, args.rounds = 2, 1.0, 0.3, 1
        args.contents = args.contents[:1]
    torch.set_num_threads(1)
    random.seed(0)
    torch.manual_seed(0)
    try:
        import decord  # noqa: F401

        no_decord = ""
    except ImportError as err:
        no_decord = f"decord does not import ({err}); pip install 'crobo[bench]'"
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; torch "
        f"{torch.__version__}, 1 thread; pairs/s per core = pairs per CPU-second of this process "
        f"(median of {args.rounds} rounds of {args.seconds / args.rounds:.1f} s per row)"
    )
    ratios, rates, disk = {}, {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for content in args.contents:
            t = time.perf_counter()
            sets = make_clips(Path(tmp), content, args.clips, args.clip_seconds)
            frames = int(args.clip_seconds * FPS)
            print(
                f"\n{content}: {args.clips} clips of {args.clip_seconds:g} s at {FPS} fps "
                f"({frames} frames), made in {time.perf_counter() - t:.0f} s"
            )
            disk.append((content, sets, frames))
            paths = [str(p) for p in list_files(sets["long_gop"], VIDEO_EXTENSIONS)]
            k16 = [str(p) for p in list_files(sets["keyint16"], VIDEO_EXTENSIONS)]
            official, n = "official (decord, PIL, float)", len(paths)
            rows = []
            if no_decord:
                print(f"  official rows skipped: {no_decord}")
            else:
                rows += [
                    Row(official, "long GOP", OfficialDataset(paths), n),
                    Row(official, "keyint 16", OfficialDataset(k16), n),
                ]
            rows += [
                Row("crobo mp4", "long GOP", crobo_dataset(sets["long_gop"], "video_folder"), n),
                Row("crobo mp4", "keyint 16", crobo_dataset(sets["keyint16"], "video_folder"), n),
                Row("shards", "long GOP -> shards", crobo_dataset(sets["shards"], "shards"), n),
            ]
            for crops in ("torch", "device"):
                ds = crobo_dataset(sets["shards"], "shards", crops)
                rows.append(Row(f"shards, {CROPS[crops]}", "long GOP -> shards", ds, n))
            order = np.random.default_rng(0)
            for _ in range(args.rounds):
                for k in order.permutation(len(rows)):
                    rows[int(k)].run(args.seconds / args.rounds)
            print("| loader | clips | pairs/s per core | wall pairs/s | ms per pair (CPU) |")
            print("| --- | --- | ---: | ---: | ---: |")
            for row in rows:
                wall = statistics.median(row.wall)
                print(
                    f"| {row.label} | {row.clips} | {row.rate:.0f} | {wall:.0f} | "
                    f"{1e3 / row.rate:.2f} |"
                )
                rates[content, row.label, row.clips] = row.rate
            base = rates.get((content, official, "long GOP"))
            if base:
                ratios[content] = ", ".join(
                    f"{rates[content, label, 'long GOP -> shards'] / base:.1f}x ({name})"
                    for label, name in (
                        ("shards", "Pillow crops"),
                        (f"shards, {CROPS['torch']}", "torch crops"),
                        (f"shards, {CROPS['device']}", "device crops, the loader's part"),
                    )
                )
                print(f"prepared / official on the same clips: {ratios[content]}")
            device = rates[content, f"shards, {CROPS['device']}", "long GOP -> shards"]
            print(f"crops on the device: {1e3 / device:.2f} ms of loader CPU per pair")
        access = frame_access(disk[0][1]["shards"], max(0.2, args.seconds / 20))
        print(
            f"\nFetching one random stored frame's bytes, CPU: {access['pread']:.0f} us by pread "
            f"at the index's offset, {access['tarfile']:.0f} us by tarfile's extractfile (members "
            f"listed once), {access['clip']:.0f} us per frame used when a clip's whole sample is "
            "read in order, as a sequential tar reader (webdataset) does (2 frames used a clip)"
        )
        print("\n| clips | disk per clip: long GOP mp4 / keyint 16 mp4 / shards | shards: prepare")
        print("| --- | --- | --- |")
        for content, sets, frames in disk:
            sizes = [
                folder_bytes(sets["long_gop"], "*.mp4"),
                folder_bytes(sets["keyint16"], "*.mp4"),
                folder_bytes(sets["shards"], "*.tar") + folder_bytes(sets["shards"], "crobo-*"),
            ]
            per = [s / args.clips / 1e6 for s in sizes]
            hours = sets["prep"] * K400_CLIPS / 3600
            tb = per[2] * K400_CLIPS / 1e6
            print(
                f"| {content} | {per[0]:.2f} / {per[1]:.2f} / {per[2]:.2f} MB "
                f"({per[2] * 1e3 / frames:.1f} kB a frame) | {sets['prep']:.2f} CPU-s a clip of "
                f"{frames} frames: Kinetics-400 ({K400_CLIPS:,} clips) {hours:,.0f} core-hours, "
                f"{tb:.2f} TB |"
            )
    print(
        f"\nCores to feed one H100 (method: the analytic FLOPs per view pair of a CroBo step, "
        f"forward and backward, crobo.models.flops, at {MFU:.0%} of {H100_BF16_DENSE / 1e12:.0f} "
        "TFLOP/s dense bf16 peak; arithmetic, not a GPU measurement: benchmarks/gpu_pretrain.py "
        f"has not run on a GPU; loader rates of the '{args.contents[0]}' clips above)"
    )
    content = args.contents[0]
    loaders = [
        ("official", (content, "official (decord, PIL, float)", "long GOP")),
        ("crobo mp4 keyint 16", (content, "crobo mp4", "keyint 16")),
        ("shards", (content, "shards", "long GOP -> shards")),
        ("shards, torch crops", (content, f"shards, {CROPS['torch']}", "long GOP -> shards")),
        ("shards, device crops", (content, f"shards, {CROPS['device']}", "long GOP -> shards")),
    ]
    loaders = [(name, key) for name, key in loaders if key in rates]
    print(
        "| encoder | GFLOP per pair | H100 pairs/s at 40% | "
        + " | ".join(f"cores: {n}" for n, _ in loaders)
        + " |"
    )
    print("| --- | ---: | ---: |" + " ---: |" * len(loaders))
    for preset in PRESETS:
        cfg = load_config(preset).model
        flops = pretrain_step_flops(cfg)
        gpu = MFU * H100_BF16_DENSE / flops
        cores = " | ".join(str(math.ceil(gpu / rates[key])) for _, key in loaders)
        print(f"| ViT-{cfg.size[0].upper()}/16 | {flops / 1e9:.1f} | {gpu:,.0f} | {cores} |")
    for content, ratio in ratios.items():
        print(f"ratio prepared / official ({content}): {ratio}")


if __name__ == "__main__":
    main()
