"""The whole tree, :class:`Config`: its sections, every cross-field rule, and what the run's algorithm and
population scheme mean, derived once. Part of :mod:`mapper_pbt.config`."""

from __future__ import annotations

from pydantic import Field, ValidationError, model_validator

from .base import _SECTION_OF, _describe, _Section
from .training import DEFAULT_STAGES, A2CConfig, EvolutionConfig, ModelConfig, PopulationConfig, RunConfig, StageConfig
from .world import EnvConfig, WorldConfig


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
        if pop.members_per_actor > 1:
            hosts = f"population.members_per_actor = {pop.members_per_actor}"
            if pop.members_per_actor > pop.size:
                raise ValueError(f"{hosts}: more members per actor than population.size = {pop.size}; expected "
                                 f"1..{pop.size}")
            if pop.num_rollout_workers != 0:
                raise ValueError(f"{hosts}: the members of one actor step their worlds in its process, but "
                                 f"population.num_rollout_workers = {pop.num_rollout_workers}; expected "
                                 "num_rollout_workers 0 with members_per_actor > 1")
            gpus = pop.member_gpus * pop.members_per_actor
            if gpus > 1 and abs(gpus - round(gpus)) > 1e-9:
                raise ValueError(f"{hosts}: an actor reserves members_per_actor x population.member_gpus = "
                                 f"{gpus:g} GPUs, and Ray gives more than one GPU only in whole GPUs; expected a "
                                 "product <= 1 or a whole number")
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
