"""The one configuration tree: frozen, validated at load, every field documented where it is declared.

Defaults are the paper's numbers (MAPPER, Liu et al. 2020, sections IV-V); where the paper is silent they are
the authors' code's (``shared/reference/mapper-code-notes.md``) or a choice stated in the field's description.

Load with :func:`load_config` from YAML plus ``a.b=value`` overrides. A YAML preset may say ``extends:
other.yaml`` to be merged over that file, and a curriculum entry ``- stage: stage1`` starts from the paper's
stage (:data:`PAPER_STAGES`); :func:`read_preset` resolves both. Unknown keys are errors, and so is any value out
of range; the :class:`~mapper_pbt.errors.ConfigError` names the field, the value and what was expected. This
package imports neither torch nor ray. Its modules: :mod:`.base` (the section base, removed fields),
:mod:`.world` (the world's sections), :mod:`.training` (network, learner, selection, population, curriculum,
run), :mod:`.tree` (:class:`Config`) and :mod:`.loading`; import every name from here.
"""


from ..errors import ConfigError, MapError
from .base import INT_RANGE, REMOVED_FIELDS, SEED_RANGE, WIDE_FIELDS
from .loading import (
    apply_overrides,
    deep_merge,
    env_config_from_kwargs,
    load_config,
    load_stored,
    read_preset,
    removed_field_error,
    validate,
    without_removed,
)
from .training import (
    A2C_RECIPES,
    DEFAULT_STAGES,
    EXPLORE_BOUNDS,
    PAPER_STAGES,
    STABLE_RECIPE,
    A2CConfig,
    EvolutionConfig,
    ExploreConfig,
    ModelConfig,
    PopulationConfig,
    RunConfig,
    StageConfig,
)
from .tree import Config
from .world import PAPER_REWARD, REWARD_PRESETS, EnvConfig, GuidanceConfig, ObservationConfig, RewardConfig, WorldConfig

__all__ = [
    "A2C_RECIPES", "DEFAULT_STAGES", "EXPLORE_BOUNDS", "INT_RANGE", "PAPER_REWARD", "PAPER_STAGES", "REMOVED_FIELDS",
    "REWARD_PRESETS", "SEED_RANGE", "STABLE_RECIPE", "WIDE_FIELDS", "A2CConfig", "Config", "ConfigError",
    "EnvConfig", "EvolutionConfig", "ExploreConfig", "GuidanceConfig", "MapError", "ModelConfig",
    "ObservationConfig", "PopulationConfig", "RewardConfig", "RunConfig", "StageConfig", "WorldConfig",
    "apply_overrides", "deep_merge", "env_config_from_kwargs", "load_config", "load_stored", "read_preset",
    "removed_field_error", "validate", "without_removed",
]
