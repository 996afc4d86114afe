import pytest

from crobo.data.sampler import BatchPlan, MicroBatchSampler
from crobo.errors import ConfigError


def global_steps(plan, seed, steps):
    """For each optimiser step, the multiset of (pass, clip) over all ranks and micro-batches."""
    per_step = [[] for _ in range(steps)]
    for rank in range(plan.world_size):
        s = MicroBatchSampler(plan, seed, rank, 0, steps)
        for i, mb in enumerate(s):
            per_step[i // plan.accum_steps].extend(mb)
    return [sorted(x) for x in per_step]


def test_global_batches_do_not_depend_on_world_size():
    # 8 clips (16 view pairs with repeats 2) per step
    one = BatchPlan(num_clips=50, repeats=2, global_batch=8, micro_batch=2, world_size=1)
    two = BatchPlan(num_clips=50, repeats=2, global_batch=8, micro_batch=2, world_size=2)
    four = BatchPlan(num_clips=50, repeats=2, global_batch=8, micro_batch=1, world_size=4)
    assert (one.accum_steps, two.accum_steps, four.accum_steps) == (4, 2, 2)
    assert one.pairs_per_step == 16
    steps = 14  # crosses pass boundaries (6 steps per pass)
    ref = global_steps(one, 0, steps)
    assert ref == global_steps(two, 0, steps) == global_steps(four, 0, steps)
    assert all(len(b) == 8 for b in ref)
    assert ref[0] != ref[6]  # a new pass has a new permutation
    assert global_steps(one, 1, 1) != ref[:1]


def test_a_pass_visits_each_clip_once_and_resume_continues():
    plan = BatchPlan(num_clips=40, repeats=1, global_batch=8, micro_batch=8)
    clips = [c for mb in MicroBatchSampler(plan, 0, 0, 0, 5) for _, c in mb]
    assert sorted(clips) == list(range(40))
    full = list(MicroBatchSampler(plan, 0, 0, 0, 10))
    assert list(MicroBatchSampler(plan, 0, 0, 3, 10)) == full[3:]


def test_the_batch_counts_clips_and_epochs_count_repeats():
    # RSP / ToBo: 1536 clips per step, each giving 2 view pairs
    plan = BatchPlan(num_clips=1536 * 100, repeats=2, global_batch=1536, micro_batch=96)
    assert (plan.clips_per_step, plan.pairs_per_step, plan.accum_steps) == (1536, 3072, 16)
    assert plan.steps_per_pass == 100
    assert plan.steps_for(400) == 200 * 100  # 400 epochs with R=2 are 200 passes
    assert plan.steps_for(40) == 20 * 100


@pytest.mark.parametrize(
    "kwargs,msg",
    [
        (dict(global_batch=16, micro_batch=6, repeats=2), "not divisible"),
        (dict(global_batch=16, micro_batch=4, repeats=2, world_size=3), "not divisible"),
        (dict(global_batch=64, micro_batch=4, repeats=1, num_clips=10), "has 10 clips"),
    ],
)
def test_plan_errors(kwargs, msg):
    args = dict(num_clips=100, repeats=2, global_batch=16, micro_batch=4, world_size=1) | kwargs
    with pytest.raises(ConfigError, match=msg):
        BatchPlan(**args)
