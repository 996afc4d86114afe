"""The expert of each kitchen task, the one that records its demonstrations.

    expert = make_expert(env)                # scripted or planned, by the env's task
    run_episode(env, seed, expert)           # -> success

The knob, the light switch and the sliding door have scripted experts
(`crobo.envs.kitchen.scripted`); the left door and the microwave, where scripting reaches its
limit, an expert that plans on the simulator's true state (`crobo.envs.kitchen.planner`),
warm-started from the scripted one. Measured success rates are in docs/kitchen.md.
"""

from __future__ import annotations

from crobo.envs.kitchen.env import KitchenEnv
from crobo.envs.kitchen.planner import PlannedExpert, PlannerConfig
from crobo.envs.kitchen.scripted import ScriptedExpert

EXPERTS: dict[str, str] = {
    "knob1_on": "scripted",
    "light_on": "scripted",
    "sdoor_open": "scripted",
    "ldoor_open": "planned",
    "micro_open": "planned",
}


def make_expert(
    env: KitchenEnv, cache=None, config: PlannerConfig | None = None
) -> ScriptedExpert | PlannedExpert:
    """The task's expert for `env`, prepared for the episode the env has started. `cache` (a
    `PlanCache`) and `config` only matter for planned experts."""
    if EXPERTS[env.task.name] == "planned":
        return PlannedExpert(env, config, cache)
    return ScriptedExpert(env)


def expert_name(expert) -> str:
    """A line for demo indexes and reports: which expert, with which settings."""
    if isinstance(expert, PlannedExpert):
        return expert.name
    return "crobo.envs.kitchen.scripted.ScriptedExpert (rehearsed plans)"


def run_episode(env: KitchenEnv, seed: int, expert=None) -> bool:
    """Reset `env` with `seed`, run the expert for the full horizon, return the success flag."""
    env.reset(seed=seed)
    if expert is None:
        expert = make_expert(env)  # its constructor prepares for this episode
    else:
        expert.reset()
    for _ in range(env.horizon):
        env.step(expert.act())
    return env.success
