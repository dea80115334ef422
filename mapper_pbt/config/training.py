"""The training sections: :class:`ModelConfig` (the network), :class:`A2CConfig` (the learner and its recipes),
:class:`ExploreConfig` and :class:`EvolutionConfig` (selection), :class:`PopulationConfig`, the curriculum's
:class:`StageConfig` and :class:`RunConfig`. Part of :mod:`mapper_pbt.config`."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, model_validator

from .base import _Section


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
    mask_occupied_moves: bool = Field(False, description="Beyond the paper: moves into a cell the agent's own "
                                      "view shows occupied by another agent or a dynamic obstacle (channel 0 = "
                                      "0.5 or 0 at the cell entered) get probability 0 in acting and in the loss: "
                                      "the world blocks every move into a cell occupied at the previous step, so "
                                      "such a move is a wait with a collision penalty. False (default): the "
                                      "paper's network.")

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        if len(self.pool_after) != len(self.pool_strides):
            raise ValueError("pool_after and pool_strides must have the same length")
        if any(not 0 <= i < len(self.conv_channels) for i in self.pool_after):
            raise ValueError(f"pool_after indices must lie in 0..{len(self.conv_channels) - 1}")
        return self


#: This project's loss shaping, measured to learn stage 1 (docs/experiments/recipe/README.md): A2CConfig's field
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
    update_chunk: int | None = Field(None, ge=64, le=2**24, description="Active samples per forward and backward "
                                     "pass of one update: a larger batch (a Monte-Carlo update of a crowd's "
                                     "episodes) is taken in chunks whose gradients add up to the one-pass "
                                     "gradient (standardised advantages from a forward without graph over the "
                                     "whole batch first), so an update's activations stay bounded. "
                                     "None (default): one pass, as the paper and the code.")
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
                                         "docs/experiments/recipe/README.md) at 1.46x the end-to-end speed on a Zen 4 "
                                         "CPU (docs/experiments/speed/). true: the same, and a CPU without native bf16 "
                                         "(emulated bf16 is slower) gives a warning when the run starts. "
                                         "false: fp32 everywhere.")
    channels_last: bool = Field(True, description="channels_last memory format for the convolutions.")
    infer_resting: bool = Field(False, description="Rollouts run the policy forward for agents resting on "
                                "their goal too (the code before issue 7's speed work). Default False: only the "
                                "agents that act are evaluated; the world ignores a resting agent's action and "
                                "the loss its sample, and the action draws are the same, so what is learned is "
                                "unchanged (docs/experiments/speed/README.md).")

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
    fitness: Literal["return", "success", "success_return", "discounted_return"] = Field(
        "return", description="What Algorithm 1 ranks the members by: 'return' (the accumulated undiscounted "
        "return R_i over the K episodes, default, as the authors' code sums it), 'discounted_return' (Algorithm 1 "
        "as written: R_i = sum over the K episodes of sum_t gamma^t r_t, gamma = a2c.gamma), and beyond the paper "
        "'success' (mean success over the K episodes: a member that learns to avoid collisions instead of reaching "
        "goals cannot spread) or 'success_return' (success, the return breaking ties). Recorded in the selection "
        "table (fitness, fitness_kind).")
    explore: ExploreConfig = ExploreConfig()


class PopulationConfig(_Section):
    """How many members and how each runs on the cluster."""

    size: int = Field(4, ge=1, le=4096, description="Population size N (4 on a laptop, 64 on a cluster).")
    member_cpus: float = Field(1.0, gt=0.0, description="CPUs reserved per member actor.")
    members_per_actor: int = Field(1, ge=1, le=4096, description="Members hosted in one Ray actor process "
                                   "(population/host.py): 1 (default), one process per member; k > 1 puts k "
                                   "members in one process (one Python, torch and Ray worker for k members: "
                                   "several times less resident memory per member), each member as before (its "
                                   "own learner, worlds, rows and checkpoints); their calls run one at a time in "
                                   "the process (member_timeout_s counts from the dispatch: it must cover k "
                                   "members' generations); the actor reserves k x the member's CPUs and GPUs.")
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


#: The paper's two curriculum stages ("Training Details"), their worlds only, written once: a preset's curriculum
#: entry ``- stage: stage1`` starts from one, its own keys merged over it (:func:`~.loading.read_preset`), and
#: DEFAULT_STAGES adds when to move on.
PAPER_STAGES: dict[str, StageConfig] = {
    # paper: "4 agents and 10 dynamic obstacles in a 20 x 20 map with 7 grid goal-sample range"
    "stage1": StageConfig(name="stage1", world=dict(map="20_20", num_agents=4, num_dynamic=10, goal_range=7)),
    # paper: "20 agents and 30 dynamic obstacles in a more complex 32 x 32 map without goal-sample limitation"
    "stage2": StageConfig(name="stage2", world=dict(map="32_32", num_agents=20, num_dynamic=30, goal_range=None)),
}

DEFAULT_STAGES = (
    PAPER_STAGES["stage1"].model_copy(update=dict(generations=200, success_threshold=0.95), deep=True),
    PAPER_STAGES["stage2"].model_copy(update=dict(generations=400), deep=True),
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
