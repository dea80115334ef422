"""How a trained policy acts, beyond its weights: the guidance it follows, the blocked-move mask, the trail
order of its trajectory channel. A policy acts the way it was trained by default (its training config); acting
any other way is an explicit *acting override*, carried by every row it produces and named in every label.

    ACTING_FIELDS                      the dotted config fields that make up "the acting"
    acting_of(config)                  {field: value} of a training config
    parse(["guidance.mode=carrot"])    an override from command-line KEY=VALUE texts (values read as YAML)
    apply(config, override)            the config acting with the override (validated: a bad value is one line)
    label(override)                    'guidance.mode=carrot, model.mask_blocked_moves=true'; '' for none

Shipped policies record both in their manifest (``policies.export``): ``trained_acting``, the acting the
network's actor was trained with, and, for a labelled variant such as ``mapper-general``, ``acting_override``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import yaml

from ..config import Config, ConfigError, load_stored

#: The fields that say how a policy acts (module doc); everything else of the config is its training or its
#: world. Corner cutting is the world's rule, not the policy's, so it is not among them.
ACTING_FIELDS = ("guidance.mode", "guidance.carrot_lookahead", "guidance.waypoint_interval",
                 "guidance.waypoint_reach", "guidance.replan_interval", "model.mask_blocked_moves",
                 "model.mask_occupied_moves", "observation.trail_order")

#: Where each acting field lives in a full config tree.
_TREE_PATH = {"guidance": ("env", "guidance"), "observation": ("env", "observation"), "model": ("model",)}

Override = tuple[tuple[str, Any], ...]


def _get(config: Config, field: str) -> Any:
    section, name = field.split(".")
    node: Any = config
    for part in _TREE_PATH[section]:
        node = getattr(node, part)
    return getattr(node, name)


def acting_of(config: Config) -> dict[str, Any]:
    """The acting fields of ``config`` (a policy's training config), as plain values."""
    return {field: _get(config, field) for field in ACTING_FIELDS}


def default_of(field: str) -> Any:
    """The default value of an acting field: what a policy trained before the field existed trained with (a
    ``trained_acting`` record without it, as in older manifests)."""
    from ..config import GuidanceConfig, ModelConfig, ObservationConfig

    section, name = field.split(".")
    model = {"guidance": GuidanceConfig, "observation": ObservationConfig, "model": ModelConfig}[section]
    return model.model_fields[name].get_default(call_default_factory=True)


def trained_value(trained: Mapping[str, Any], field: str) -> Any:
    """``field`` of a ``trained_acting`` record; its default (``default_of``) where the record predates it."""
    return trained[field] if field in trained else default_of(field)


def normalise(override: Mapping[str, Any] | Iterable[tuple[str, Any]] | None, where: str = "acting") -> Override:
    """``override`` as a sorted tuple of (field, value), each field checked against :data:`ACTING_FIELDS`."""
    items = dict(override.items() if isinstance(override, Mapping) else (override or ()))
    for field in items:
        if field not in ACTING_FIELDS:
            raise ConfigError(f"{where}: {field!r} is not an acting field; expected one of {', '.join(ACTING_FIELDS)}")
    return tuple(sorted(items.items()))


def parse(texts: Sequence[str], where: str = "--act") -> Override:
    """KEY=VALUE texts (VALUE read as YAML, as ``--set``) as an override."""
    items = {}
    for text in texts:
        key, sep, value = str(text).partition("=")
        if not sep or not key:
            raise ConfigError(f"{where} {text!r}: expected FIELD=VALUE, FIELD one of {', '.join(ACTING_FIELDS)}")
        try:
            items[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ConfigError(f"{where} {text!r}: the value is not YAML ({error.problem})") from None
    return normalise(items, where)


def apply(config: Config, override: Override, where: str = "acting") -> Config:
    """``config`` with the override's fields replaced, validated as a stored config (a bad value is a
    :class:`ConfigError` naming the field)."""
    if not override:
        return config
    tree = config.model_dump(mode="json")
    for field, value in override:
        section, name = field.split(".")
        node = tree
        for part in _TREE_PATH[section]:
            node = node[part]
        node[name] = value
    return load_stored(tree, where)


def without_noops(config: Config, override: Override) -> Override:
    """The entries of ``override`` that change ``config`` (an override equal to the training is no override)."""
    trained = acting_of(config)
    return tuple((field, value) for field, value in override if trained[field] != value)


def label(override: Override) -> str:
    """'field=value, ...' (YAML spelling of the values); '' for no override."""
    def text(value: Any) -> str:
        return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()

    return ", ".join(f"{field}={text(value)}" for field, value in override)
