"""Pre-training samples: a clip source, the view sampler and per-sample mask noise.

Every draw for sample (pass, index) comes from np.random.default_rng([seed, pass, index]), so a
sample is the same whichever worker, process or resume produces it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from crobo.data.clip_source import ClipSource
from crobo.data.views import ViewSampler


class PretrainDataset(Dataset):
    """Args:
    source: where frames come from (see docs/DESIGN.md, ClipSource).
    views: cuts the (source, target) pair from a frame or frame pair.
    repeats: view pairs per clip visit (repeated sampling), all from one decode.
    num_patches: N, for the mask noise.
    seed: the run's seed.
    """

    def __init__(
        self, source: ClipSource, views: ViewSampler, repeats: int, num_patches: int, seed: int
    ):
        self.source, self.views = source, views
        self.repeats, self.num_patches, self.seed = repeats, num_patches, seed
        gap = views.cfg.frame_gap
        # whole numbers are frame counts; fractions are seconds (data.gap_unit=seconds)
        self.gap = (
            tuple(int(g) if float(g).is_integer() else g for g in gap)
            if views.cfg.needs_later_frame
            else None
        )

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, key: tuple[int, int]) -> dict[str, torch.Tensor]:
        pass_index, index = key
        rng = np.random.default_rng([self.seed, pass_index, index])
        bad_before = len(getattr(self.source, "bad", ()))
        frames = self.source.read(index, rng, self.repeats, self.gap)
        # broken clips this draw hit and replaced (RobustSource; 0 for a plain source)
        skipped = len(getattr(self.source, "bad", ())) - bad_before
        pairs = [self.views(frame, later, rng) for frame, later in frames]
        noise = rng.random((self.repeats, self.num_patches), dtype=np.float32)  # (R, N)
        return {
            "source": torch.from_numpy(np.stack([p.source for p in pairs])),  # (R, S, S, 3) uint8
            "target": torch.from_numpy(np.stack([p.target for p in pairs])),  # (R, S, S, 3) uint8
            "noise": torch.from_numpy(noise),
            "skipped": torch.tensor(skipped),  # () int
        }


def flatten_repeats(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """(b, R, ...) -> (b*R, ...): clips x repeats become the batch of view pairs (per-clip
    entries such as `skipped`, (b,), are left out)."""
    return {k: v.reshape(-1, *v.shape[2:]) for k, v in batch.items() if v.ndim >= 2}
