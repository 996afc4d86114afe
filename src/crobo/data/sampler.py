"""Which clips go into which micro-batch, for any world size.

The batch counts clips, as RSP's and ToBo's code does: each optimiser step takes the next
`global_batch` clips of the pass's permutation (each clip gives `repeats` view pairs) and splits
them into `accum x world` micro-batches of `micro_batch` clips. The global batch, its order and
the schedule depend only on (seed, step), never on the number of processes, and any split sums
to the same gradient, so 1 process x 2 accumulation steps equals 2 processes x 1 (up to float
order).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from crobo.errors import ConfigError


@dataclass(frozen=True)
class BatchPlan:
    """Args:
    num_clips: clips in the source.
    repeats: view pairs per clip visit (repeated sampling).
    global_batch: clips per optimiser step, all processes together.
    micro_batch: clips per process per forward pass.
    world_size: processes.
    """

    num_clips: int
    repeats: int
    global_batch: int
    micro_batch: int
    world_size: int = 1

    def __post_init__(self) -> None:
        G, M, W = self.global_batch, self.micro_batch, self.world_size
        if G % (M * W):
            raise ConfigError(
                f"optim.global_batch ({G} clips) is not divisible by optim.micro_batch ({M}) x "
                f"{W} processes; choose a micro_batch that divides {G // W if G % W == 0 else G} "
                "evenly"
            )
        if self.steps_per_pass < 1:
            raise ConfigError(
                f"the data has {self.num_clips} clips but one step needs {G} "
                "(optim.global_batch counts clips); lower the batch or add data"
            )

    @property
    def accum_steps(self) -> int:
        return self.global_batch // (self.micro_batch * self.world_size)

    @property
    def clips_per_step(self) -> int:
        return self.global_batch

    @property
    def pairs_per_step(self) -> int:
        return self.global_batch * self.repeats

    @property
    def clips_per_micro(self) -> int:
        return self.micro_batch

    @property
    def steps_per_pass(self) -> int:
        return self.num_clips // self.clips_per_step  # the tail of each pass is dropped

    def steps_for(self, epochs: float) -> int:
        """Optimiser steps for `epochs` (an epoch = one sample per clip; a pass = `repeats`
        epochs)."""
        return int(round(epochs / self.repeats * self.steps_per_pass))


def pass_permutation(num_clips: int, seed: int, pass_index: int) -> np.ndarray:
    return np.random.default_rng([seed, pass_index, 0x5EED]).permutation(num_clips)


class MicroBatchSampler:
    """Yields this rank's micro-batches of (pass, clip index) from `start_step` to `total_steps`."""

    def __init__(self, plan: BatchPlan, seed: int, rank: int, start_step: int, total_steps: int):
        self.plan, self.seed, self.rank = plan, seed, rank
        self.start_step, self.total_steps = start_step, total_steps

    def __len__(self) -> int:
        return max(0, self.total_steps - self.start_step) * self.plan.accum_steps

    def micro_batch(self, step: int, micro: int) -> list[tuple[int, int]]:
        p = self.plan
        pass_index, within = divmod(step, p.steps_per_pass)
        perm = pass_permutation(p.num_clips, self.seed, pass_index)
        chunk = perm[
            within * p.clips_per_step : (within + 1) * p.clips_per_step
        ]  # this step's clips
        part = micro * p.world_size + self.rank
        sub = chunk[part * p.clips_per_micro : (part + 1) * p.clips_per_micro]
        return [(pass_index, int(i)) for i in sub]

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for step in range(self.start_step, self.total_steps):
            for micro in range(self.plan.accum_steps):
                yield self.micro_batch(step, micro)
