"""An expert that plans on the simulator's true state: MPPI over action sequences.

    expert = PlannedExpert(env)            # plans each episode when the env is reset
    expert.reset(); action = expert.act()  # the plan's action for step env.t

Scripting with inverse kinematics reaches its limit on the left door (the handle leaves the
arm's reach before the door is open far enough) and on the microwave (a handle held by
friction slips). Here the expert optimises the episode's 50 actions on copies of the simulator
instead (physics only, no rendering; states saved and restored with `mj_getState` /
`mj_setState`), warm-started from the scripted expert's actions:

- at each step t, `samples` action sequences of length min(horizon, 50 - t) are drawn around
  the current plan (Gaussian noise of std `noise`, clipped to [-1, 1]; the plan itself is one
  of them), each rolled out from the current state, and scored by `rollout_cost`;
- the plan becomes their average weighted by exp(-(cost - best) / (temperature x spread)),
  with spread = median - best (MPPI); once a sampled sequence reaches the end of the episode
  with the task solved on more than 5 steps, that sequence is kept as it is;
- a warm start that already succeeds is kept without planning;
- the plan's first action is applied and the window moves on. A pass is one such episode; a
  failed pass warm-starts the next from its own actions, up to `passes` passes.

MuJoCo is deterministic, so the planned actions replayed from the same seed repeat the planned
episode exactly: the expert plans in a private copy of the environment at `reset()` and then
plays the plan back open-loop.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from crobo.envs.kitchen.control import tool_pose
from crobo.envs.kitchen.env import HORIZON, N_ROBOT, SUCCESS_MIN_SOLVED_STEPS, KitchenEnv
from crobo.envs.kitchen.env import apply_action as _apply
from crobo.envs.kitchen.scripted import ScriptedExpert
from crobo.errors import ConfigError

# Cost of one simulated step (lower is better), in units of the task joint's full range:
REACH_WEIGHT = 0.3  # per metre between the tool point and the task's interaction site
OTHER_WEIGHT = 2.0  # per tolerance another object strays beyond half its tolerance
SOLVED_BONUS = 0.5  # per step on which the task is solved
SUCCESS_WEIGHT = 5.0  # per solved step of the episode, up to the 6 a success needs


@dataclass(frozen=True)
class PlannerConfig:
    """MPPI settings (see the module docstring). `budget()` counts simulated control steps."""

    samples: int = 16
    horizon: int = 20
    noise: float = 0.3
    passes: int = 3
    temperature: float = 0.1

    def __post_init__(self) -> None:
        if min(self.samples, self.horizon, self.passes) < 1:
            raise ConfigError(f"planner samples, horizon and passes must be >= 1: {self}")
        if self.noise <= 0 or self.temperature <= 0:
            raise ConfigError(f"planner noise and temperature must be > 0: {self}")

    def budget(self) -> int:
        """Simulated control steps of the full `passes` (an upper bound: planning stops at the
        first successful pass)."""
        window = sum(min(self.horizon, HORIZON - t) for t in range(HORIZON))
        return self.passes * self.samples * window

    def times(self, factor: int) -> PlannerConfig:
        """The same planner with `factor` x the passes (the ceiling measurement's budget)."""
        return replace(self, passes=self.passes * factor)


@dataclass
class PlanResult:
    """A planned episode: its actions and what they achieve."""

    actions: np.ndarray  # (50, 9) normalised actions
    success: bool
    solved_steps: int
    passes: int  # passes run
    sim_steps: int  # control steps simulated while planning
    progress: float  # the task joint's final value


class Rollouts:
    """Physics-only rollouts of action sequences from a saved state of `env`'s simulator."""

    def __init__(self, env: KitchenEnv) -> None:
        mj = env._mj
        self._mj, self.env = mj, env
        self._spec = mj.mjtState.mjSTATE_INTEGRATION
        self._state = np.zeros(mj.mj_stateSize(env.model, self._spec))
        self._scratch = mj.MjData(env.model)
        m = env.model
        self._site = m.site(env.task.site).id
        joint = m.joint(env.task.joint)
        self._span = float(joint.range[1] - joint.range[0])
        self.steps = 0

    def save(self) -> None:
        """Remember the env's current simulator state as the start of the next rollouts."""
        self._mj.mj_getState(self.env.model, self.env.data, self._state, self._spec)

    def cost(self, actions: np.ndarray) -> tuple[float, int]:
        """Roll `actions` (H, 9) out from the saved state; (cost, solved steps of the episode
        by its end when the window reaches it)."""
        env, d = self.env, self._scratch
        self._mj.mj_setState(env.model, d, self._state, self._spec)
        total, solved = 0.0, 0
        for action in actions:
            _apply(env.model, d, action, env.dt)
            step, ok = self.step_cost(d)
            total += step
            solved += ok
        self.steps += len(actions)
        solved += env.solved_steps
        return total - SUCCESS_WEIGHT * min(solved, SUCCESS_MIN_SOLVED_STEPS + 1), solved

    def step_cost(self, d) -> tuple[float, bool]:
        """One simulated state's cost and whether the task is solved in it."""
        env = self.env
        err = env.goal_error(d.qpos)  # (15,) in tolerances
        solved = bool(np.all(err < 1.0))
        others = np.delete(err, env.task_index)
        reach = np.linalg.norm(tool_pose(env.model, d)[0] - d.site_xpos[self._site])
        progress = abs(env.task_progress(d.qpos) - env.task.goal)
        cost = (
            progress / self._span
            + REACH_WEIGHT * reach
            + OTHER_WEIGHT * float(np.sum(np.maximum(others - 0.5, 0.0)))
            - SOLVED_BONUS * solved
        )
        return cost, solved


def plan_episode(env: KitchenEnv, seed: int, config: PlannerConfig, warm: np.ndarray) -> PlanResult:
    """Plan the episode of `seed` in `env` (which it resets and steps), starting from the
    actions `warm` (50, 9); returns the best pass (a success, else the most solved steps).
    A warm start that already succeeds is returned as it is (0 passes)."""
    rng = np.random.default_rng([seed, 1])  # the plan is a function of the seed
    rollouts = Rollouts(env)
    plan = np.array(warm, dtype=np.float64)
    env.reset(seed=seed)
    for action in plan:
        env.step(action)
    best = PlanResult(plan.copy(), env.success, env.solved_steps, 0, 0, env.task_progress())
    if best.success:
        return best
    done = 0
    for done in range(1, config.passes + 1):
        env.reset(seed=seed)
        for t in range(HORIZON):
            h = min(config.horizon, HORIZON - t)
            rollouts.save()
            nominal = plan[t : t + h]
            noise = rng.normal(0.0, config.noise, (config.samples, h, N_ROBOT))
            samples = np.clip(nominal[None] + noise, -1.0, 1.0)  # (K, h, 9)
            samples[0] = nominal
            scored = [rollouts.cost(s) for s in samples]
            costs = np.array([c for c, _ in scored])
            solved = np.array([s for _, s in scored])
            if t + h == HORIZON and solved.max() > SUCCESS_MIN_SOLVED_STEPS:
                plan[t:] = samples[int(np.argmax(solved - 1e-6 * costs))]
            else:
                spread = max(float(np.median(costs) - costs.min()), 1e-6)
                w = np.exp(-(costs - costs.min()) / (config.temperature * spread))  # (K,)
                plan[t : t + h] = np.tensordot(w / w.sum(), samples, axes=1)
            env.step(plan[t])
        result = PlanResult(
            plan.copy(),
            env.success,
            env.solved_steps,
            done,
            rollouts.steps,
            env.task_progress(),
        )
        if (result.success, result.solved_steps) > (best.success, best.solved_steps):
            best = result
        if result.success:
            break
    best.passes, best.sim_steps = done, rollouts.steps
    return best


class PlannedExpert:
    """An expert for a `KitchenEnv` that plans each episode (see the module docstring); call
    `reset()` after each env reset, then `act()` once per step.

    Args:
        env: the environment (its task and episode seed select the plan).
        config: MPPI settings.
        cache: where finished plans are kept and looked up (a `PlanCache`), or None.
    """

    def __init__(self, env: KitchenEnv, config: PlannerConfig | None = None, cache=None) -> None:
        self.env = env
        self.config = config or PlannerConfig()
        self.cache = cache
        self._private: KitchenEnv | None = None
        self.result: PlanResult | None = None
        self._planned_seed: int | None = None
        self.reset()

    @property
    def name(self) -> str:
        settings = ", ".join(f"{k}={v}" for k, v in asdict(self.config).items())
        return f"crobo.envs.kitchen.planner.PlannedExpert ({settings})"

    def reset(self) -> None:
        """Plan (or look up) the episode the env has just started."""
        env, seed = self.env, self.env.episode_seed
        if seed == self._planned_seed:
            return  # the same episode again (e.g. reset right after construction)
        found = self.cache.load(env.task.name, seed, self.config) if self.cache else None
        if found is None:
            if self._private is None:
                self._private = KitchenEnv(env.task, size=16)
            self._private.reset(seed=seed)
            warm = scripted_actions(self._private, seed)
            found = plan_episode(self._private, seed, self.config, warm)
            if self.cache:
                self.cache.save(env.task.name, seed, self.config, found)
        self.result, self._planned_seed = found, seed

    def act(self) -> np.ndarray:
        """(9,) the plan's action for the env's current step."""
        return self.result.actions[self.env.t].copy()


def scripted_actions(env: KitchenEnv, seed: int) -> np.ndarray:
    """(50, 9) the rehearsed scripted expert's actions for the episode of `seed` (warm start)."""
    env.reset(seed=seed)
    expert = ScriptedExpert(env)
    actions = []
    for _ in range(HORIZON):
        actions.append(expert.act())
        env.step(actions[-1])
    return np.array(actions)
