"""The suite file and the methods of ``mapper-pbt eval`` (:mod:`mapper_pbt.evaluation.suite` runs them): a
suite (:func:`load_suite`: pydantic, frozen, unknown keys are errors) is a base seed, a chunk size, the
observation every method is held to and its settings (a world each, flat :class:`~mapper_pbt.config.WorldConfig`
fields); a method (:func:`parse_method`) is 'random', 'lra_star', a shipped policy, a checkpoint or run dir, or
NAME=SPEC; :func:`method_env` is the environment a method plays a setting in (module doc of ``suite``)."""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..config import EnvConfig, ObservationConfig, WorldConfig, validate
from ..errors import ConfigError, MapperError
from ..results.storage import is_uri, location
from ..seeds import EVAL_SEED_DOMAIN, evaluation_seed  # noqa: F401 - EVAL_SEED_DOMAIN: part of this API

BUILTIN_METHODS = ("lra_star", "random")
_METHOD_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


class EvaluationError(MapperError, ValueError):
    """The evaluation cannot start: a method cannot run a setting, the run already holds these rows, ..."""


# ---------------------------------------------------------------------- the suite file
class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


_WORLD_FIELDS = frozenset(WorldConfig.model_fields)


def _explain(error: ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc'])) or '(root)'} = {e.get('input')!r}: {e['msg']}"
                     for e in error.errors())


class SettingSpec(_Frozen):
    """One cell of a suite: a world population on a map, and how many seeded episodes to play in it."""

    name: str = Field(..., min_length=1, description="The setting's name: the `setting` column, partition.")
    map: str = Field(..., description="Bundled map name, a .map path, or 'random' (see WorldConfig.map).")
    num_agents: int = Field(..., ge=1, le=4096, description="Agents per episode.")
    num_dynamic: int = Field(..., ge=0, le=4096, description="Dynamic obstacles per episode.")
    goal_range: int | None = Field(None, ge=1, description="Starts within +/- goal_range cells of their "
                                   "goal; None = anywhere on the map (the paper's Table I).")
    episodes: int = Field(100, ge=1, description="Seeded episodes of this setting (the same for every "
                          "method).")
    world: dict[str, Any] = Field(default_factory=dict, description="Any other WorldConfig field "
                                  "(time_limit, corner_cutting, random_height, ...); in YAML they may be "
                                  "given flat.")

    @model_validator(mode="before")
    @classmethod
    def _gather_world_fields(cls, data: Any) -> Any:
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        if isinstance(data.get("map"), int | float) and not isinstance(data["map"], bool):
            raise ValueError(f"map = {data['map']!r}: expected a map name; YAML reads 20_20 as the number "
                             "2020, so quote map names: map: '20_20'")
        extra = {key: data.pop(key) for key in list(data)
                 if key not in cls.model_fields and key in _WORLD_FIELDS}
        if extra:
            data["world"] = {**dict(data.get("world") or {}), **extra}
        return data

    @model_validator(mode="after")
    def _check_world(self) -> SettingSpec:
        self.world_config()
        return self

    def world_config(self) -> WorldConfig:
        """The WorldConfig of this setting (ValueError naming the field when it is invalid)."""
        tree = {**self.world, "map": self.map, "num_agents": self.num_agents, "num_dynamic": self.num_dynamic,
                "goal_range": self.goal_range}
        try:
            return WorldConfig.model_validate(tree)
        except ValidationError as error:
            raise ValueError(f"setting {self.name!r}: {_explain(error)}") from None


class Suite(_Frozen):
    """A fixed, seeded evaluation suite (module doc)."""

    name: str = Field(..., min_length=1, description="The suite's name: the `suite` column.")
    seed: int = Field(0, ge=0, description="Base seed: episode e of setting s is seeded "
                      "episode_seed(seed, s, e).")
    settings: tuple[SettingSpec, ...] = Field(..., min_length=1, description="The settings, in report order.")
    observation: dict[str, Any] = Field(default_factory=dict, description="ObservationConfig fields every "
                                        "method must match (a policy trained otherwise is refused).")
    episodes_per_chunk: int = Field(4, ge=1, le=10_000, description="Episodes per chunk (one remote call on "
                                    "Ray, one progress step): a few, so chunks balance across workers and a "
                                    "lost worker loses little. Formerly episodes_per_task (still read, with a "
                                    "warning).")
    description: str = Field("", description="Free text: what the suite reproduces.")

    @model_validator(mode="before")
    @classmethod
    def _renamed_keys(cls, data: Any) -> Any:
        if not isinstance(data, Mapping) or "episodes_per_task" not in data:
            return data
        data = dict(data)
        old = data.pop("episodes_per_task")
        if "episodes_per_chunk" in data:
            raise ValueError(f"episodes_per_task = {old!r} and episodes_per_chunk = {data['episodes_per_chunk']!r}: "
                             "episodes_per_task is the old name of episodes_per_chunk; expected only "
                             "episodes_per_chunk")
        warnings.warn(f"suite key episodes_per_task = {old!r} is renamed episodes_per_chunk (a chunk: the "
                      "episodes of one remote call); read as episodes_per_chunk, rename the key",
                      FutureWarning, stacklevel=2)
        data["episodes_per_chunk"] = old
        return data

    @model_validator(mode="after")
    def _check(self) -> Suite:
        names = [s.name for s in self.settings]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"settings: names {repeated} appear more than once; expected unique names")
        try:
            ObservationConfig.model_validate(self.observation)
        except ValidationError as error:
            raise ValueError(f"observation: {_explain(error)}") from None
        return self

    def with_episodes(self, episodes: int | None) -> Suite:
        """The suite with every setting's episodes replaced (``--episodes``); None keeps it."""
        if episodes is None:
            return self
        if episodes < 1:
            raise ConfigError(f"--episodes {episodes}: expected >= 1")
        return self.model_copy(update={"settings": tuple(s.model_copy(update={"episodes": episodes})
                                                         for s in self.settings)})


def load_suite(path: str | Path) -> Suite:
    """Read and validate a suite YAML; ConfigError naming the file, the field and the value otherwise."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ConfigError(f"suite file {str(path)!r}: cannot read ({error.strerror})") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"suite file {str(path)!r}: not valid YAML ({error})") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"suite file {str(path)!r}: expected a mapping with name, seed and settings, got "
                          f"{type(tree).__name__}")
    return validate(Suite, tree, f"suite file {str(path)!r}")


#: The world seed of episode e of a setting (``seeds.evaluation_seed``).
episode_seed = evaluation_seed


# ---------------------------------------------------------------------- methods
@dataclass(frozen=True)
class Method:
    """``name``: the `method` column; ``spec``: 'lra_star', 'random', a shipped policy name or a checkpoint
    path."""

    name: str
    spec: str

    @property
    def builtin(self) -> bool:
        return self.spec in BUILTIN_METHODS


def parse_method(text: str) -> Method:
    """'lra_star', 'random', a shipped policy name ('mapper', ...), a checkpoint file or run directory, or
    NAME=SPEC (to name the column)."""
    from ..learning.policies import is_name

    if text in BUILTIN_METHODS:
        return Method(text, text)
    name, _, uri = ("", "", text) if is_uri(text) else text.partition("=")
    if is_uri(uri):  # a run or checkpoint on object storage (NAME=URI names its column)
        found = location(uri)
        if not found.exists():
            raise ConfigError(f"--method {text!r}: {uri!r} does not exist; expected a run directory or checkpoint "
                              "file there")
        return Method(name or (found.stem if found.is_file() else found.name), uri)
    if not Path(text).exists() and is_name(text):
        return Method(text, text)
    if not Path(text).exists() and "=" in text:
        name, spec = text.split("=", 1)
        if _METHOD_NAME.fullmatch(name) and "/" not in name:
            return Method(name, spec)
    path = Path(text)
    if not path.exists():
        from ..learning.policies import known_names

        raise ConfigError(f"--method {text!r}: expected {' or '.join(map(repr, BUILTIN_METHODS))}, a shipped "
                          f"policy ({', '.join(known_names())}), an existing checkpoint file or run directory, "
                          "or NAME=SPEC")
    resolved = path.resolve()
    name = resolved.stem if resolved.is_file() else resolved.name
    return Method(name, text)


def method_env(method: Method, setting: SettingSpec, suite: Suite,
               trained: EnvConfig | None = None) -> EnvConfig:
    """The environment ``method`` plays ``setting`` in (module doc); ``trained``: a policy's training env."""
    base = trained if trained is not None else EnvConfig()
    tree = {"world": setting.world_config().model_dump(),
            "observation": {**base.observation.model_dump(), **suite.observation},
            "guidance": base.guidance.model_dump(), "reward": base.reward.model_dump()}
    return validate(EnvConfig, tree, f"setting {setting.name!r}, method {method.name!r}")
