"""The one configuration tree: frozen, validated at load, every field documented where it is declared.

Defaults are the paper's numbers (MAPPER, Liu et al. 2020, sections IV-V); where the paper is silent they are
the authors' code's (``shared/reference/mapper-code-notes.md``) or a choice stated in the field's description.

Load with :func:`load_config` from YAML plus ``a.b=value`` overrides. Unknown keys are errors, and so is any
value out of range; the :class:`~mapper_pbt.errors.ConfigError` names the field, the value and what was
expected. This module imports neither torch nor ray.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from .errors import ConfigError, MapError
from .map_specs import parse_spec, varies_with_seed

#: Every integer field must fit the kernels' int32 (world state, counters, step limits), seeds excepted: a
#: field whose name ends in ``seed`` is 64-bit (numpy seeds and ``SeedSequence`` entropy), and so are the
#: run-level budgets that never reach a kernel (WIDE_FIELDS).
INT_RANGE = (-(2**31), 2**31 - 1)
SEED_RANGE = (-(2**63), 2**63 - 1)
WIDE_FIELDS = frozenset({"max_agent_steps"})


#: Fields that were in the tree and did nothing, with what to do instead. A config file or ``--set`` that sets
#: one is refused (:func:`load_config`, one line naming the field); a *stored* tree (a run's manifest, a
#: checkpoint's config, a shipped policy's ``manifest.json``) is read without them (:func:`load_stored`).
REMOVED_FIELDS: dict[str, str] = {
    "a2c.greedy_eval": "it never changed anything: learned policies sample their actions unless the command "
                       "says otherwise; expected no such key (use `mapper-pbt eval --greedy` or `render --greedy` "
                       "for argmax actions)",
    "run.checkpoint_every": "it never changed anything: every generation is checkpointed, which selection, "
                            "member restarts and --resume rely on; expected no such key",
}


def _check_int_range(value: Any, name: str) -> Any:
    if isinstance(value, tuple | list):
        for item in value:
            _check_int_range(item, name)
    elif isinstance(value, int) and not isinstance(value, bool):
        wide = name.endswith("seed") or name in WIDE_FIELDS
        low, high = SEED_RANGE if wide else INT_RANGE
        if not low <= value <= high:
            kind = "a 64-bit integer" if wide else "int32, the kernels' integer type"
            raise ValueError(f"expected an integer in {low}..{high} ({kind})")
    return value


class _Section(BaseModel):
    # allow_inf_nan=False: NaN and infinities are refused by every float field (no field means "unbounded"
    # by inf; None does that where it is allowed), so a NaN reward cannot surface generations later.
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _refuse_removed(cls, data: Any) -> Any:
        # A tree validated directly (not through load_config, which names the file or override first).
        if isinstance(data, dict):
            for dotted, reason in REMOVED_FIELDS.items():
                section, field = dotted.split(".")
                if field in data and cls is _SECTION_OF.get(section):
                    raise ValueError(f"{dotted} = {data[field]!r}: removed; {reason}")
        return data

    @field_validator("*", mode="after")
    @classmethod
    def _integers_fit(cls, value: Any, info: ValidationInfo) -> Any:
        return _check_int_range(value, info.field_name or "")


class WorldConfig(_Section):
    """The grid world: map, population of the world, rules of motion and episode length."""

    map: str = Field("20_20", description="Bundled map name (20_20, 32_32, 60_65_easy, 60_65_hard, 120_130, "
                     "costco, ...), a path to a MovingAI .map file, 'random', or a generated map "
                     "'generate:KIND?NAME=VALUE&...' (mapper_pbt.map_specs; KIND warehouse, random, rooms, maze).")
    random_height: int = Field(32, ge=2, le=1024, description="Rows of a map='random' map.")
    random_width: int = Field(32, ge=2, le=1024, description="Columns of a map='random' map (may differ).")
    random_density: float = Field(0.15, ge=0.0, lt=1.0, description="Obstacle share of a random map.")
    random_map_seed: int | None = Field(None, description="Seed of the random map; None derives it from each "
                                        "world's seed, so every world gets its own map.")
    map_pool: tuple[str, ...] | None = Field(None, description="Maps to draw from instead of `map` (each "
                                             "entry as `map` accepts: a bundled name, a .map file, 'random', a "
                                             "generate: spec; a spec without seed= is a family, one layout per "
                                             "seed); when set, `map` is not used. An entry is drawn uniformly "
                                             "(repeat one to weight it) per world or per episode (map_draw). "
                                             "Maps of different sizes may be mixed: the world is as large as "
                                             "the largest map the pool can give, the cells beyond a smaller map "
                                             "are obstacles (mapper_pbt.world.map_source).")
    map_draw: Literal["per_world", "per_episode"] = Field("per_world", description="'per_world' (default, as "
                                                          "before): each world keeps one map for the run (a "
                                                          "pool entry drawn from its seed; 'random' and "
                                                          "generate: specs without seed= are drawn from its "
                                                          "seed). 'per_episode': every episode draws its map "
                                                          "anew, entry and map seed from (world seed, episode "
                                                          "index) (seeds.episode_map; bit 45, never an "
                                                          "evaluation suite's seed); each episode row's `map` "
                                                          "names the map it was played on. Needs map_pool or "
                                                          "a map that varies with its seed.")
    num_agents: int = Field(4, ge=1, le=4096, description="Learning agents per world (paper stage 1: 4).")
    num_dynamic: int = Field(10, ge=0, le=4096, description="Dynamic obstacles per world (paper stage 1: 10).")
    non_cooperative_share: float = Field(0.5, ge=0.0, le=1.0, description="Share of dynamic obstacles that "
                                         "ignore agents (paper: 0.5; the authors' code: 0.6).")
    goal_range: int | None = Field(7, ge=1, description="Starts lie within +/- goal_range cells (a square "
                                   "window) of their goal; None = anywhere (paper stage 1: 7, stage 2: None).")
    corner_cutting: bool = Field(False, description="Allow a diagonal step past a static obstacle on one side. "
                                 "Default False (the MovingAI octile rule; a robot cannot pass through a shelf "
                                 "corner); the authors' code allows it.")
    done_agents: Literal["stay", "disappear"] = Field("stay", description="An agent on its goal stays there, "
                                                     "visible and blocking (paper, code), or leaves the map.")
    time_limit: int | None = Field(None, ge=1, description="Episode length in steps; None = time_limit_factor "
                                   "x the longest initial A* path (the code's rule).")
    time_limit_factor: float = Field(4.0, gt=0.0, le=1000.0, description="Multiplier of the longest initial A* "
                                     "path length (at most 1000, so the step limit fits an integer).")
    done_fraction: float = Field(1.0, gt=0.0, le=1.0, description="The episode ends once at least this share of "
                                 "agents is done (paper: all; the code: more than 0.99).")
    heuristic: Literal["octile", "euclidean"] = Field("octile", description="A* heuristic; both are admissible "
                                                       "for 8-connected moves of cost 1 and sqrt(2).")
    dynamic_goal_pool: int = Field(1024, ge=1, description="Dynamic obstacles draw goals from at most this many "
                                   "free cells per map (all of them on maps up to this size), so each goal's "
                                   "cost-to-go field is computed once and shared; it costs 4 bytes x cells per "
                                   "goal drawn.")
    dynamic_view_radius: int = Field(7, ge=1, le=64, description="How far a dynamic obstacle sees the entities "
                                     "it replans around.")
    dynamic_patience: int | None = Field(10, ge=1, le=2**31 - 1, description="Steps without moving after which "
                                         "a dynamic obstacle gives up its goal and draws the next one; None = "
                                         "never (the authors' obstacles). Default 10: without it obstacles jam "
                                         "for good in the hard maps' passages (docs/experiments/recipe.md).")

    @model_validator(mode="before")
    @classmethod
    def _map_is_a_name(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("map"), int | float) and not isinstance(data["map"], bool):
            raise ValueError(f"map = {data['map']!r}: expected a map name; YAML reads 20_20 as the number 2020, "
                             "so quote map names: map: '20_20'")
        pool = data.get("map_pool") if isinstance(data, dict) else None
        if pool is not None:
            if isinstance(pool, str) or not isinstance(pool, list | tuple):
                raise ValueError(f"map_pool = {pool!r}: expected a list of map names or specs, or null")
            for index, entry in enumerate(pool):
                if not isinstance(entry, str) or not entry:
                    hint = ("; YAML reads 20_20 as the number 2020, so quote map names"
                            if isinstance(entry, int | float) and not isinstance(entry, bool) else "")
                    raise ValueError(f"map_pool[{index}] = {entry!r}: expected a map name, a .map file, 'random' "
                                     f"or a generate: spec{hint}")
        return data

    @model_validator(mode="after")
    def _check(self) -> WorldConfig:
        if self.map == "random" and self.random_height * self.random_width < 2:
            raise ValueError("random map needs at least 2 cells")
        for where, spec in [("map", self.map)] + [(f"map_pool[{i}]", e) for i, e in enumerate(self.map_pool or ())]:
            if spec.startswith("generate:"):  # a generated map's spec: checked now, not when a world starts
                try:
                    parse_spec(spec)
                except MapError as error:
                    raise ValueError(str(error) if where == "map" else f"{where}: {error}") from None
        if self.map_pool is not None and not self.map_pool:
            raise ValueError("map_pool = []: expected at least one map, or null (then `map` is used)")
        if self.map_draw == "per_episode":
            if self.random_map_seed is not None:
                raise ValueError(f"random_map_seed = {self.random_map_seed}: it fixes the map seed, but map_draw "
                                 "= 'per_episode' draws one per episode; expected random_map_seed null")
            if self.map_pool is None and not varies_with_seed(self.map):
                raise ValueError(f"map_draw = 'per_episode': map = {self.map!r} is one fixed map; expected a "
                                 "map_pool, 'random' or a generate: spec without seed=")
        return self


class ObservationConfig(_Section):
    """The 3 x (2r+1) x (2r+1) egocentric image and the waypoint vector (code notes, 'Observation')."""

    view_radius: int = Field(7, ge=1, le=32, description="Sensing range r; the image is (2r+1)^2 "
                             "(paper: 7, i.e. 15 x 15).")
    trajectory: bool = Field(True, description="Channel 1 shows trajectories; False is the 'w/o traj' ablation "
                             "(channel 1 constant 1).")
    agent_trail: tuple[float, ...] = Field((-0.3, -0.2, -0.1), description="Added at other agents' positions "
                                           "of t-1, t-2, ... (older is fainter; its length is the history).")
    dynamic_trail: tuple[float, ...] = Field((-0.8, -0.7, -0.6), description="Added at dynamic obstacles' "
                                             "positions of t-1, t-2, ...; same length as agent_trail.")
    trail_order: Literal["recent_strongest", "paper"] = Field("recent_strongest", description="Which end of "
                                                             "the trail gets the strongest value. "
                                                             "'recent_strongest' (the authors' code): t-1 gets the "
                                                             "first value of each trail. 'paper' (its text: an "
                                                             "earlier point 'has a smaller value than the later "
                                                             "one'): the order is reversed, t-1 gets the last.")

    @model_validator(mode="after")
    def _check(self) -> ObservationConfig:
        if len(self.agent_trail) != len(self.dynamic_trail) or not 1 <= len(self.agent_trail) <= 8:
            raise ValueError(f"agent_trail and dynamic_trail must have the same length 1..8, got "
                             f"{len(self.agent_trail)} and {len(self.dynamic_trail)}")
        return self

    @property
    def image_shape(self) -> tuple[int, int, int]:
        side = 2 * self.view_radius + 1
        return (3, side, side)


class GuidanceConfig(_Section):
    """The global planner's reference path and the waypoints the policy heads for (paper IV-D)."""

    enabled: bool = Field(True, description="False is the 'w/o guid' ablation: the vector points to the final "
                          "goal, channel 2 is constant, no off-route term.")
    mode: Literal["waypoints", "carrot"] = Field("waypoints", description="'waypoints': A* on the static map "
                                                  "at reset, waypoints every waypoint_interval cells (paper). "
                                                  "'carrot': A* every step on the static map plus seen "
                                                  "entities, waypoint carrot_lookahead cells ahead (the code).")
    waypoint_interval: int = Field(5, ge=1, description="Cells between waypoints along the path. 5 keeps the "
                                   "next waypoint inside a 7-cell view even after a short detour.")
    waypoint_reach: float = Field(1.5, ge=0.0, description="Switch to the next waypoint once within this "
                                  "Euclidean distance of the current one (1.5 = on it or adjacent).")
    replan_interval: int = Field(0, ge=0, description="Re-plan the reference path from the agent's cell every "
                                 "N steps (0 = never; the paper notes it may be updated rarely).")
    carrot_lookahead: int = Field(3, ge=1, description="'carrot' mode: the waypoint is this many path cells ahead.")


#: Table II of the paper: the reward's one statement. RewardConfig's field defaults are these values and the
#: 'paper' preset is this dict, so neither restates the other.
PAPER_REWARD: dict[str, float | bool] = dict(
    move=-0.1, wait=-0.5, collision_static=-5.0, collision_agent=-5.0, collision_dynamic=-5.0, oscillation=-0.3,
    oscillation_on_wait=False, off_route_weight=0.3, goal=30.0)

REWARD_PRESETS: dict[str, dict[str, float | bool]] = {
    "paper": PAPER_REWARD,
    # The authors' code (code notes, 'Reward').
    "code": dict(move=-0.01, wait=-0.02, collision_static=-5.0, collision_agent=-0.25, collision_dynamic=-0.25,
                 oscillation=-0.3, oscillation_on_wait=True, off_route_weight=0.5, goal=30.0),
}


class RewardConfig(_Section):
    """Per-agent per-step reward (Table II). ``preset`` fills every field; fields given explicitly win."""

    preset: Literal["paper", "code"] = Field("paper", description="Named value set: 'paper' (Table II) or "
                                             "'code' (the authors' code).")
    # Defaults: Table II (PAPER_REWARD), stated once above.
    move: float = Field(PAPER_REWARD["move"], description="Step penalty for a move (or attempted move).")
    wait: float = Field(PAPER_REWARD["wait"], description="Step penalty for waiting (higher than moving, to "
                        "encourage exploring).")
    collision_static: float = Field(PAPER_REWARD["collision_static"], description="Blocked by a static obstacle "
                                    "or the map edge.")
    collision_agent: float = Field(PAPER_REWARD["collision_agent"], description="Blocked by another agent "
                                   "(occupied, swap, contest, crossing).")
    collision_dynamic: float = Field(PAPER_REWARD["collision_dynamic"], description="Blocked by a dynamic "
                                     "obstacle.")
    oscillation: float = Field(PAPER_REWARD["oscillation"], description="Returning to the cell of two steps ago.")
    oscillation_on_wait: bool = Field(PAPER_REWARD["oscillation_on_wait"], description="Also fire the oscillation "
                                      "penalty when standing still (the code does).")
    off_route_weight: float = Field(PAPER_REWARD["off_route_weight"], ge=0.0, description="lambda: weight of the "
                                    "Euclidean distance to the nearest reference-path cell.")
    goal: float = Field(PAPER_REWARD["goal"], description="Reward for reaching the goal, given once.")

    @model_validator(mode="before")
    @classmethod
    def _expand_preset(cls, data: Any) -> Any:
        if isinstance(data, dict):
            preset = data.get("preset", "paper")
            if preset in REWARD_PRESETS:
                return {**REWARD_PRESETS[preset], **data}
        return data


class EnvConfig(_Section):
    """Everything one world needs: its rules, the observation, guidance and reward."""

    world: WorldConfig = WorldConfig()
    observation: ObservationConfig = ObservationConfig()
    guidance: GuidanceConfig = GuidanceConfig()
    reward: RewardConfig = RewardConfig()


class ModelConfig(_Section):
    """The actor-critic network (paper IV-D, code notes 'Network'; about 115k parameters by default)."""

    conv_channels: tuple[int, ...] = Field((32, 32, 32, 64, 64, 32), description="3x3 convolutions, padding 1.")
    pool_after: tuple[int, ...] = Field((2, 5), description="0-based conv indices followed by a max-pool.")
    pool_kernel: int = Field(3, ge=1, description="Max-pool kernel size (the code: 3).")
    pool_strides: tuple[int, ...] = Field((3, 2), description="Stride of each max-pool (the code: 3, then 2).")
    image_fc: int = Field(64, ge=1, description="FC after flattening the image features.")
    vector_fc: int = Field(64, ge=1, description="FC on the waypoint vector.")
    shared_fc: tuple[int, ...] = Field((64, 64), description="The two shared FC layers after concatenation.")
    head_hidden: int = Field(32, ge=1, description="Hidden width of the policy and value heads.")
    activation: Literal["relu", "linear"] = Field("relu", description="Between convolutions; 'linear' copies "
                                                  "the code's missing nonlinearity (a bug).")
    mask_blocked_moves: bool = Field(False, description="Beyond the paper: moves the agent's own view shows to "
                                     "be blocked by a static obstacle or the map's edge (channel 0 = -1 at the "
                                     "cell entered, or for a diagonal at either cell it passes, as the world's "
                                     "rule without corner cutting) get probability 0 in acting and in the loss. "
                                     "False (default): the paper's network, which learns to avoid them.")

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        if len(self.pool_after) != len(self.pool_strides):
            raise ValueError("pool_after and pool_strides must have the same length")
        if any(not 0 <= i < len(self.conv_channels) for i in self.pool_after):
            raise ValueError(f"pool_after indices must lie in 0..{len(self.conv_channels) - 1}")
        return self


#: This project's loss shaping, measured to learn stage 1 (docs/experiments/recipe.md): A2CConfig's field
#: defaults are these values and the 'stable' recipe is this dict.
STABLE_RECIPE: dict[str, Any] = dict(reward_scale=0.1, normalize_advantage=True, max_grad_norm=5.0)

A2C_RECIPES: dict[str, dict[str, Any]] = {
    "stable": STABLE_RECIPE,
    # The paper's plain A2C (III-B, Algorithm 1): raw rewards and advantages, no clipping.
    "paper": dict(reward_scale=1.0, normalize_advantage=False, max_grad_norm=None),
}


class A2CConfig(_Section):
    """The learner: n-step A2C with bootstrapping (paper III-B)."""

    gamma: float = Field(0.99, gt=0.0, le=1.0, description="Discount factor (paper: 0.99).")
    lr: float = Field(3e-4, gt=0.0, le=1.0, description="Adam learning rate (paper: 3e-4; PRIMAL*: 5e-5).")
    n_steps: int = Field(16, ge=1, le=4096, description="Rollout length per update (steps of every world).")
    entropy_coef: float = Field(0.01, ge=0.0, description="Entropy bonus weight (the code: 0.01).")
    value_coef: float = Field(0.5, ge=0.0, description="Value-loss weight (standard A2C; the code's 0.001 is an "
                              "option).")
    entropy_reduction: Literal["mean", "episode_sum"] = Field("mean", description="How the entropy bonus "
                                                              "adds over a batch: 'mean' over its active "
                                                              "samples (default), or 'episode_sum', the "
                                                              "authors' code: summed over each agent's "
                                                              "episode, averaged over the episodes (agent "
                                                              "trajectories) in the batch, so a 60-step "
                                                              "episode weighs its entropy 60 times.")
    critic_warmup_updates: int = Field(0, ge=0, le=10**7, description="A learner's first N updates train the "
                                       "value head alone (loss (R - V)^2, every other weight untouched), so a "
                                       "policy started from another task's weights (--init-from) meets "
                                       "advantages from values fitted to the new task. Counted per learner "
                                       "from its fresh start (a resume or a weight copy carries the count on). "
                                       "0 (default): none, as the paper.")
    # max_grad_norm, normalize_advantage, reward_scale: defaults from STABLE_RECIPE, stated once above.
    max_grad_norm: float | None = Field(STABLE_RECIPE["max_grad_norm"], gt=0.0, description="Gradient clipping; "
                                        "None disables it. 5 trims rare spikes; at 0.5 (a common A2C value) the "
                                        "value head's gradient filled the whole clipped norm and the policy "
                                        "stopped learning.")
    normalize_advantage: bool = Field(STABLE_RECIPE["normalize_advantage"], description="Standardise "
                                      "advantages over each batch's active samples. Without it the -5 collision "
                                      "and +30 goal terms give advantages of a size that swamps the entropy "
                                      "bonus, and the policy collapses onto 'wait'.")
    reward_scale: float = Field(STABLE_RECIPE["reward_scale"], gt=0.0, description="Rewards are multiplied "
                                "by this for the learner only, so value targets are of order 1 (the goal's +30 "
                                "becomes 3); results report unscaled returns. With 1.0 stage 1 collapsed onto "
                                "'wait' (measured).")
    recipe: Literal["stable", "paper"] = Field("stable", description="Named loss shaping; fields given "
                                               "explicitly win. 'stable' (this project's default): reward_scale "
                                               "0.1, standardised advantages, max_grad_norm 5. 'paper': the "
                                               "paper's plain A2C: reward_scale 1, raw advantages, no gradient "
                                               "clipping (the code notes list none).")
    returns: Literal["nstep", "monte_carlo"] = Field("nstep", description="'nstep': an update every n_steps "
                                                     "with bootstrapped returns. 'monte_carlo': Algorithm 1's "
                                                     "inner loop, one update per episode of every world with "
                                                     "undiscounted-to-the-end (gamma-discounted) returns and no "
                                                     "bootstrap; n_steps is then unused.")
    bf16: bool | Literal["auto"] = Field("auto", description="bf16 autocast for the rollouts' and the "
                                         "learner's forward/backward (weights, losses and Adam stay fp32). "
                                         "'auto' (default): where the CPU has native bf16 (AMX or AVX512-BF16) "
                                         "or on a GPU, fp32 elsewhere; stage 1 learns as in fp32 (3 seeds each, "
                                         "docs/experiments/recipe.md) at 1.46x the end-to-end speed on a Zen 4 "
                                         "CPU (speed.md). true: the same, and a CPU without native bf16 "
                                         "(emulated bf16 is slower) gives a warning when the run starts. "
                                         "false: fp32 everywhere.")
    channels_last: bool = Field(True, description="channels_last memory format for the convolutions.")
    infer_resting: bool = Field(False, description="Rollouts run the policy forward for agents resting on "
                                "their goal too (the code before issue 7's speed work). Default False: only the "
                                "agents that act are evaluated; the world ignores a resting agent's action and "
                                "the loss its sample, and the action draws are the same, so what is learned is "
                                "unchanged (docs/experiments/speed.md).")

    @model_validator(mode="before")
    @classmethod
    def _expand_recipe(cls, data: Any) -> Any:
        if isinstance(data, dict):
            recipe = data.get("recipe", "stable")
            if recipe in A2C_RECIPES:
                return {**A2C_RECIPES[recipe], **data}
        return data


#: evolution.explore's defaults: what may move and within which bounds. The learning rate and the entropy
#: weight span a decade or two around the paper's and the code's values; the penalties span the paper's
#: (-5 for every kind) and the code's (-0.25 for agents and dynamic obstacles) tables.
EXPLORE_BOUNDS: dict[str, tuple[float, float]] = {
    "lr": (1e-5, 3e-3), "entropy_coef": (1e-4, 0.1), "collision_static": (-10.0, -0.5),
    "collision_agent": (-5.0, -0.05), "collision_dynamic": (-5.0, -0.05)}


class ExploreConfig(_Section):
    """Population-based training's explore step (beyond the paper; Jaderberg et al. 2017, as Ray Tune's
    ``PopulationBasedTraining`` does it): a member replaced by selection takes the winner's weights *and* its
    hyperparameters, each perturbed: with ``resample_probability`` drawn afresh within its bounds (log-uniform
    for a positive range, uniform otherwise), else multiplied by one of ``perturbation_factors`` and clipped to
    the bounds. The collision penalties shape only the reward the member learns from; the world's reward, the
    reported returns and so selection by return stay the config's."""

    enabled: bool = Field(False, description="Perturb a replaced member's hyperparameters (off: the paper).")
    parameters: tuple[Literal["lr", "entropy_coef", "collision_static", "collision_agent", "collision_dynamic"],
                      ...] = Field(("lr", "entropy_coef", "collision_static", "collision_agent",
                                    "collision_dynamic"), min_length=1,
                                   description="Which hyperparameters move (the others stay the config's).")
    bounds: dict[str, tuple[float, float]] = Field(default_factory=lambda: dict(EXPLORE_BOUNDS),
                                                   description="(low, high) of each parameter; a value is "
                                                   "clipped into it. Defaults: EXPLORE_BOUNDS.")
    perturbation_factors: tuple[float, ...] = Field((0.8, 1.2), min_length=1, description="Factors drawn "
                                                    "uniformly (Ray Tune's default 0.8 and 1.2).")
    resample_probability: float = Field(0.25, ge=0.0, le=1.0, description="Chance of a fresh draw within the "
                                        "bounds instead of a factor (Ray Tune's default 0.25).")

    @model_validator(mode="after")
    def _check(self) -> ExploreConfig:
        bounds = {**EXPLORE_BOUNDS, **self.bounds}
        for name, pair in bounds.items():
            if name not in EXPLORE_BOUNDS:
                raise ValueError(f"evolution.explore.bounds: {name!r} unknown; expected some of "
                                 f"{', '.join(EXPLORE_BOUNDS)}")
            low, high = pair
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"evolution.explore.bounds.{name} = {list(pair)}: expected finite low < high")
            if name in ("lr", "entropy_coef") and low <= 0.0:
                raise ValueError(f"evolution.explore.bounds.{name} = {list(pair)}: expected low > 0")
        for factor in self.perturbation_factors:
            if not (math.isfinite(factor) and factor > 0.0):
                raise ValueError(f"evolution.explore.perturbation_factors: {factor!r}: expected numbers > 0")
        object.__setattr__(self, "bounds", bounds)
        return self


class EvolutionConfig(_Section):
    """Evolutionary selection (Algorithm 1)."""

    eta: float = Field(2.0, ge=0.0, description="Evolution rate eta (paper: 2).")
    interval_episodes: int = Field(50, ge=1, description="K: episodes each member completes per generation "
                                   "(paper: 50).")
    reset_optimizer: bool = Field(False, description="A replaced member gets fresh Adam state instead of the "
                                  "winner's (default: weights and optimiser state move together).")
    enabled: bool = Field(True, description="False trains the members independently (no selection).")
    fitness: Literal["return", "success", "success_return"] = Field(
        "return", description="What Algorithm 1 ranks the members by (beyond the paper): 'return' (the paper's "
        "accumulated return R_i, default), 'success' (mean success over the K episodes: a member that learns to "
        "avoid collisions instead of reaching goals cannot spread) or 'success_return' (success, the return "
        "breaking ties). Recorded in the selection table (fitness, fitness_kind).")
    explore: ExploreConfig = ExploreConfig()


class PopulationConfig(_Section):
    """How many members and how each runs on the cluster."""

    size: int = Field(4, ge=1, le=4096, description="Population size N (4 on a laptop, 64 on a cluster).")
    member_cpus: float = Field(1.0, gt=0.0, description="CPUs reserved per member actor.")
    num_rollout_workers: int = Field(0, ge=0, le=256, description="Rollout-worker actors per member; 0 = "
                                     "in-process rollouts (right on a small machine).")
    worlds_per_worker: int = Field(4, ge=1, le=1024, description="Worlds each rollout worker steps together.")
    worker_cpus: float = Field(1.0, gt=0.0, description="CPUs per rollout-worker actor.")
    interaction: Literal["self", "mixed", "shared"] = Field(
        "self", description="'self': a member controls all learning agents of its worlds; 'mixed': some "
        "agents are driven by snapshots of other members' policies; 'shared' (the paper's population): "
        "every world holds agents of several members, all acting with their members' current weights and "
        "each member learning from its own slots only: with size <= num_agents every world holds every member, "
        "slot k belonging to member k mod size; with more members than agents the worlds draw their members "
        "(population/slots.py: each host's worlds deal one slot to each of the num_agents members of its window "
        "on a seeded ring, redrawn per episode, so every member plays the same number of slots at every step "
        "and weight traffic grows linearly in size).")
    mixed_share: float = Field(0.5, ge=0.0, lt=1.0, description="'mixed': share of agents driven by others.")
    shared_weight_refresh: int = Field(1, ge=1, le=1000, description="'shared': rounds between refreshes of the "
                                       "other members' weights in a member's worlds. 1 (default): every agent "
                                       "acts with its member's latest weights (updates.policy_lag = 0); R > 1 "
                                       "moves R times less weight data between nodes (a population of 64 moves "
                                       "63 x 0.5 MB into each node per refresh) at up to R - 1 updates of lag.")
    member_gpus: float = Field(0.0, ge=0.0, le=64.0, description="GPUs reserved per member actor; fractional "
                               "shares one GPU (0.25: four members per GPU). > 0 puts the member's learner on "
                               "the GPU (bf16 autocast there with a2c.bf16); 0 (default): CPU.")
    rollout_device: Literal["cpu", "learner"] = Field("cpu", description="Where rollout inference runs: 'cpu', "
                                                      "or 'learner' (the learner's device: the GPU with "
                                                      "member_gpus > 0) for in-process rollouts.")
    placement_timeout_s: float | None = Field(600.0, gt=0.0, description="How long train waits for the cluster "
                                              "to hold the whole population (a placement group reserving every "
                                              "member's resources) before generation 0; None waits for ever "
                                              "(an autoscaling cluster grows meanwhile).")
    max_restarts: int = Field(3, ge=0, description="Ray restarts of a dead member actor.")
    member_timeout_s: float = Field(600.0, gt=0.0, description="How long the coordinator waits for a member's "
                                    "generation before going on without it.")


class StageConfig(_Section):
    """One curriculum stage: world overrides and when to move on."""

    name: str = Field(..., min_length=1, description="Stage name, stored in every result row.")
    world: dict[str, Any] = Field(default_factory=dict, description="WorldConfig fields that differ in this stage.")
    generations: int | None = Field(None, ge=1, description="Move on after this many generations.")
    success_threshold: float | None = Field(None, ge=0.0, le=1.0, description="Move on once the population's "
                                            "best mean success reaches this.")


DEFAULT_STAGES = (
    StageConfig(name="stage1", world=dict(map="20_20", num_agents=4, num_dynamic=10, goal_range=7),
                generations=200, success_threshold=0.95),
    StageConfig(name="stage2", world=dict(map="32_32", num_agents=20, num_dynamic=30, goal_range=None),
                generations=400),
)


class RunConfig(_Section):
    """The run as a whole."""

    seed: int = Field(0, description="Root seed; every member, world and selection draw derives from it.")
    output: str = Field("results", description="Directory under which <run_id>/ is written: a path or an "
                        "object-store URI (s3://bucket/prefix, gs://...; credentials from the environment).")
    max_generations: int | None = Field(None, ge=1, description="Stop after this many generations in total.")
    max_wall_time_s: float | None = Field(None, gt=0.0, description="Stop after this much wall time.")
    max_agent_steps: int | None = Field(None, ge=1, description="Stop after the generation in which the "
                                        "population's agent-steps reach this (equal budgets across runs).")
    alert_window: int = Field(10, ge=2, description="Generations over which a member whose return rises while "
                          "its success falls is flagged as reward hacking (the `alerts` table); a slower fall is "
                          "flagged over twice this window (mapper_pbt.population.alerts).")
    stop_on_alert: bool = Field(False, description="End the run after the generation in which the population's "
                                "reward-hacking alert fires (its mean return rose while its mean success fell over "
                                "run.alert_window generations, or slowly over twice that); its checkpoints up to "
                                "then are kept.")
    compact_results: bool = Field(True, description="Merge each complete generation's result files into one "
                                  "file per table (results.compact): about 3 files per generation instead of 2 "
                                  "per member, which object storage and big populations need.")
    torch_threads: int = Field(1, ge=1, description="torch threads per process (1 on shared cores).")
    storage_retry_s: float = Field(120.0, ge=0.0, le=86400.0, description="How long an outage of the object "
                                   "store (run.output s3://...: connection refused, timeouts, 5xx answers) is "
                                   "waited out, retrying with backoff, before the run stops with the --resume "
                                   "command; 0 = stop at the first failure (mapper_pbt.results.storage).")
    algorithm: Literal["mapper", "a3c"] = Field("mapper", description="'mapper': evolutionary A2C population; "
                                                "'a3c': PRIMAL*-style one shared network, asynchronous workers.")


#: The section class of each top-level key of REMOVED_FIELDS (filled once the classes exist).
_SECTION_OF: dict[str, type[BaseModel]] = {}


class Config(_Section):
    """The whole tree. ``env`` is the base world; each curriculum stage overrides its ``world``."""

    env: EnvConfig = EnvConfig()
    model: ModelConfig = ModelConfig()
    a2c: A2CConfig = A2CConfig()
    evolution: EvolutionConfig = EvolutionConfig()
    population: PopulationConfig = PopulationConfig()
    curriculum: tuple[StageConfig, ...] = Field(DEFAULT_STAGES, min_length=1, description="Stages in order.")
    run: RunConfig = RunConfig()

    @model_validator(mode="after")
    def _check_stages(self) -> Config:
        for index, stage in enumerate(self.curriculum):
            try:
                WorldConfig.model_validate({**self.env.world.model_dump(), **stage.world})
            except ValidationError as error:
                raise ValueError(f"curriculum[{index}] ({stage.name}).world: {_describe(error)}") from None
            if index < len(self.curriculum) - 1 and stage.generations is None and stage.success_threshold is None:
                raise ValueError(f"curriculum[{index}] ({stage.name}) never ends: set generations or "
                                 "success_threshold")
        if self.model.mask_blocked_moves:
            for index, stage in enumerate(self.curriculum):
                if self.stage_env(index).world.corner_cutting:
                    raise ValueError(f"model.mask_blocked_moves = true masks diagonals past a static obstacle, "
                                     f"but curriculum[{index}] ({stage.name}) has world.corner_cutting = true; "
                                     "expected corner_cutting false (the default) with the mask")
        pop = self.population
        if self.run.algorithm == "a3c" and pop.size != 1:
            raise ValueError(f"population.size = {pop.size}: run.algorithm 'a3c' trains one shared network; "
                             "expected 1")
        if pop.interaction == "shared":
            if self.run.algorithm == "a3c":
                raise ValueError("population.interaction = 'shared': run.algorithm 'a3c' trains one network; "
                                 "expected interaction 'self'")
            if pop.num_rollout_workers != 0:
                raise ValueError(f"population.num_rollout_workers = {pop.num_rollout_workers}: interaction "
                                 "'shared' steps each member's worlds in the member's own process; expected 0")
        explore = self.evolution.explore
        if explore.enabled:
            if not self.evolves:
                raise ValueError("evolution.explore.enabled = true: explore acts on the members selection "
                                 "replaces; expected evolution.enabled true and run.algorithm 'mapper'")
            start = {"lr": self.a2c.lr, "entropy_coef": self.a2c.entropy_coef,
                     **{name: getattr(self.env.reward, name) for name in
                        ("collision_static", "collision_agent", "collision_dynamic")}}
            field = {"lr": "a2c.lr", "entropy_coef": "a2c.entropy_coef"}
            for name in explore.parameters:
                low, high = explore.bounds[name]
                if not low <= start[name] <= high:
                    raise ValueError(f"{field.get(name, 'env.reward.' + name)} = {start[name]:g}: outside "
                                     f"evolution.explore.bounds.{name} [{low:g}, {high:g}]; expected a value "
                                     "inside the bounds it is explored in")
        if pop.rollout_device == "learner" and pop.num_rollout_workers != 0:
            raise ValueError(f"population.rollout_device = 'learner': rollout-worker actors "
                             f"(num_rollout_workers = {pop.num_rollout_workers}) run on their own CPUs; expected "
                             "num_rollout_workers 0 (in-process rollouts) or rollout_device 'cpu'")
        return self

    # The one owner of what run.algorithm means for the population: 'a3c' trains one shared network with
    # asynchronous workers, so no selection and no other member's agents in its worlds.
    @property
    def asynchronous(self) -> bool:
        """Each rollout worker's batch is applied when it arrives (run.algorithm 'a3c')."""
        return self.run.algorithm == "a3c"

    @property
    def evolves(self) -> bool:
        """Selection runs at the end of each generation (evolution.enabled, and not 'a3c')."""
        return self.evolution.enabled and not self.asynchronous

    @property
    def effective_interaction(self) -> str:
        """How members meet in their worlds: population.interaction, 'self' for 'a3c' (one member, no
        other member to mix with; 'shared' with 'a3c' is refused at load)."""
        return "self" if self.asynchronous else self.population.interaction

    @property
    def effective_mixed_share(self) -> float:
        """The share of each world's agents that follow another member's snapshot (0 unless 'mixed')."""
        return self.population.mixed_share if self.effective_interaction == "mixed" else 0.0

    def stage_env(self, index: int) -> EnvConfig:
        """The EnvConfig of curriculum stage ``index`` (base env with the stage's world overrides)."""
        stage = self.curriculum[index]
        world = WorldConfig.model_validate({**self.env.world.model_dump(), **stage.world})
        return self.env.model_copy(update={"world": world})


_SECTION_OF.update(a2c=A2CConfig, run=RunConfig)


def removed_field_error(tree: Any, source: str, prefix: str = "") -> ConfigError | None:
    """The error for the first removed field (REMOVED_FIELDS) that ``tree`` sets, or None."""
    if not isinstance(tree, dict):
        return None
    for dotted, reason in REMOVED_FIELDS.items():
        section, field = dotted.split(".")
        node = tree.get(section)
        if isinstance(node, dict) and field in node:
            return ConfigError(f"{source}: {prefix}{dotted} = {node[field]!r}: removed; {reason}")
    return None


def without_removed(tree: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a stored config tree without the fields REMOVED_FIELDS names (they did nothing)."""
    out = copy.deepcopy(dict(tree))
    for dotted in REMOVED_FIELDS:
        section, field = dotted.split(".")
        node = out.get(section)
        if isinstance(node, dict):
            node.pop(field, None)
    return out


def load_stored(tree: Mapping[str, Any], source: str) -> Config:
    """A Config from a tree this project wrote earlier (a run's ``config_json``, a checkpoint's or a shipped
    policy's config): fields removed since (REMOVED_FIELDS) are dropped, everything else validated."""
    return validate(Config, without_removed(tree) if isinstance(tree, Mapping) else tree, source)


def _describe(error: ValidationError) -> str:
    parts = []
    for item in error.errors():
        where = ".".join(str(p) for p in item["loc"])
        message = str(item["msg"]).removeprefix("Value error, ")
        if not where and isinstance(item.get("input"), dict):
            parts.append(message)  # a cross-field rule: its message names the fields and values itself
            continue
        value = item.get("input")
        shown = repr(value) if not isinstance(value, dict) else "{...}"
        parts.append(f"field {where or '(root)'!r} = {shown}: {message}")
    return "; ".join(parts)


def _set_path(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in nested dicts; a numeric key indexes a list (``curriculum.0.generations``)."""
    keys = dotted.split(".")
    node: Any = tree
    for depth, key in enumerate(keys):
        last = depth == len(keys) - 1
        where = ".".join(keys[: depth + 1])
        if isinstance(node, list):
            if not key.isdigit() or int(key) >= len(node):
                raise ConfigError(f"override {dotted!r}: {where!r}: expected an index 0..{len(node) - 1}")
            if last:
                node[int(key)] = value
                return
            node = node[int(key)]
            continue
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {'.'.join(keys[:depth])!r} is not a section")
        if last:
            node[key] = value
            return
        if node.get(key) is None:
            node[key] = {}
        node = node[key]


def apply_overrides(tree: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Return a copy of ``tree`` with ``a.b=value`` overrides applied; values are parsed as YAML scalars."""
    tree = copy.deepcopy(tree)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. population.size=8")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override {item!r}: empty key")
        value = yaml.safe_load(raw) if raw.strip() else None
        if isinstance(value, int | float) and not isinstance(value, bool) and "_" in raw:
            value = raw.strip()  # YAML 1.1 reads 20_20 as 2020; an underscore means a name like a map's
        _set_path(tree, key, value)
    return tree


def validate(model: type[BaseModel], tree: dict[str, Any], source: str = "config") -> Any:
    """Validate ``tree`` as ``model``, turning pydantic's error into a ConfigError naming field and value."""
    try:
        return model.model_validate(tree)
    except ValidationError as error:
        raise ConfigError(f"{source}: {_describe(error)}") from None


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Load a Config from a YAML file (or the defaults when ``path`` is None) plus overrides."""
    tree: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        source = str(path)
        try:
            text = Path(path).read_bytes().decode("utf-8")
        except OSError as error:
            raise ConfigError(f"config file {str(path)!r}: cannot read ({error.strerror})") from None
        except UnicodeDecodeError as error:
            raise ConfigError(f"config file {str(path)!r}: not UTF-8 text (byte {error.start}: "
                              f"{error.reason}); expected a YAML file") from None
        try:
            loaded = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ConfigError(f"config file {str(path)!r}: not valid YAML "
                              f"({' '.join(str(error).split())})") from None
        if loaded is None:
            # An empty file would silently start the full default (paper) run; `{}` says so on purpose.
            raise ConfigError(f"config file {str(path)!r}: empty (no YAML mapping); expected a mapping of "
                              "overrides, or '{}' to run the defaults (the full paper curriculum)")
        if not isinstance(loaded, dict):
            raise ConfigError(f"config file {str(path)!r}: expected a mapping at the top, got "
                              f"{type(loaded).__name__}")
        tree = loaded
        if (error := removed_field_error(tree, f"config file {str(path)!r}")) is not None:
            raise error
    keys = [o.split("=", 1)[0].strip() for o in overrides]
    for item, key in zip(overrides, keys, strict=True):
        if key in REMOVED_FIELDS:
            raise ConfigError(f"override {item!r}: {key}: removed; {REMOVED_FIELDS[key]}")
    world_sets = [key.split(".", 2)[2] for key in keys if key.startswith("env.world.") and key.count(".") == 2]
    file_world = (tree.get("env") or {}).get("world") if isinstance(tree.get("env"), dict) else None
    file_world = dict(file_world) if isinstance(file_world, dict) else {}
    if (world_sets or any(k.startswith("curriculum.") for k in keys)) and "curriculum" not in tree:
        tree["curriculum"] = [stage.model_dump() for stage in DEFAULT_STAGES]  # so its stages can be indexed
    tree = apply_overrides(tree, overrides)
    _apply_world_overrides(tree, world_sets, keys)
    config = validate(Config, tree, source)
    _check_shadowing(config, {k: v for k, v in file_world.items() if k not in world_sets}, source)
    return config


def _apply_world_overrides(tree: dict[str, Any], fields: list[str], keys: list[str]) -> None:
    """``--set env.world.X=v`` applies to every curriculum stage: a stage that sets X gets v too, unless the
    same command names that stage's field (``--set curriculum.N.world.X=...``), which wins for stage N."""
    stages = tree.get("curriculum")
    if not fields or not isinstance(stages, list):
        return
    value = tree["env"]["world"]
    for index, stage in enumerate(stages):
        world = stage.get("world") if isinstance(stage, dict) else None
        if not isinstance(world, dict):
            continue
        for field in fields:
            if field in world and f"curriculum.{index}.world.{field}" not in keys:
                world[field] = value[field]


def _check_shadowing(config: Config, file_world: dict[str, Any], source: str) -> None:
    """A config file's ``env.world.X`` that a curriculum stage also sets would never be used: an error
    naming the stage field (``--set env.world.X`` instead applies to every stage)."""
    for field, value in file_world.items():
        for index, stage in enumerate(config.curriculum):
            if field in stage.world:
                raise ConfigError(f"{source}: env.world.{field} = {value!r} is shadowed by curriculum[{index}] "
                                  f"({stage.name}).world.{field} = {stage.world[field]!r}, which that stage uses "
                                  f"instead; expected it in the stage (curriculum.{index}.world.{field}), or "
                                  f"--set env.world.{field}=... to set it for every stage")


def env_config_from_kwargs(**kwargs: Any) -> EnvConfig:
    """Build an EnvConfig from flat keyword arguments named as in the tree.

    World fields go at the top (``map=``, ``num_agents=``, ``seed`` is not part of it); the sections
    ``observation``, ``guidance`` and ``reward`` may be given as dicts, or their fields flat when the name is
    unambiguous (``view_radius=5``, ``off_route_weight=0.0``).
    """
    sections: dict[str, dict[str, Any]] = {"world": {}, "observation": {}, "guidance": {}, "reward": {}}
    owners = {
        name: section
        for section, model in (("world", WorldConfig), ("observation", ObservationConfig),
                               ("guidance", GuidanceConfig), ("reward", RewardConfig))
        for name in model.model_fields
    }
    for key, value in kwargs.items():
        if key in sections and isinstance(value, dict):
            sections[key].update(value)
        elif key in owners:
            sections[owners[key]][key] = value
        else:
            raise ConfigError(f"environment option {key!r} = {value!r}: unknown; expected one of "
                              f"{sorted(owners)} or a section {sorted(sections)}")
    return validate(EnvConfig, sections, "environment options")
