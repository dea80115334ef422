"""Loading a tree: YAML plus ``a.b=value`` overrides (:func:`load_config`), a preset that extends another and
names the paper's stages (:func:`read_preset`), a stored tree without removed fields (:func:`load_stored`),
one section from a mapping (:func:`validate`), and the one-line errors that name the field, the value and what
was expected. Part of :mod:`mapper_pbt.config`."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError
from .base import REMOVED_FIELDS, _describe
from .training import DEFAULT_STAGES, PAPER_STAGES
from .tree import Config
from .world import EnvConfig, GuidanceConfig, ObservationConfig, RewardConfig, WorldConfig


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


def _read_yaml(path: Path) -> dict[str, Any]:
    """One config file's own mapping, with the one-line errors for a file that is not one."""
    try:
        text = path.read_bytes().decode("utf-8")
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
    if (error := removed_field_error(loaded, f"config file {str(path)!r}")) is not None:
        raise error
    return loaded


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``: mappings merge key by key, anything else (a list, a scalar, null) in
    ``over`` replaces what ``base`` has. Neither argument is changed."""
    out = copy.deepcopy(dict(base))
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _extended(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The file's mapping merged over the one its ``extends`` names (relative to its folder), recursively."""
    tree = _read_yaml(path)
    if "extends" not in tree:
        return tree
    target = tree.pop("extends")
    expected = "expected the path of a YAML preset relative to this file's folder, e.g. 'stage1.yaml'"
    if not isinstance(target, str) or not target.strip():
        raise ConfigError(f"config file {str(path)!r}: extends = {target!r}: {expected}")
    parent = path.parent / target
    if not parent.is_file():
        raise ConfigError(f"config file {str(path)!r}: extends = {target!r}: no such file ({parent}); {expected}")
    if parent.resolve() in {step.resolve() for step in chain}:
        files = " -> ".join(str(step) for step in (*chain, parent))
        raise ConfigError(f"config file {str(chain[0])!r}: extends makes a cycle ({files}); expected a chain "
                          "that ends in a file without extends")
    return deep_merge(_extended(parent, (*chain, parent)), tree)


def _named_stages(tree: dict[str, Any], source: str) -> None:
    """Replace each curriculum entry ``{stage: NAME, ...}`` by PAPER_STAGES[NAME] with the entry's other keys
    merged over it (``world:`` merges field by field), in place."""
    stages = tree.get("curriculum")
    if not isinstance(stages, list):
        return
    for index, entry in enumerate(stages):
        if not isinstance(entry, dict) or "stage" not in entry:
            continue
        name = entry["stage"]
        if not isinstance(name, str) or name not in PAPER_STAGES:
            raise ConfigError(f"{source}: curriculum.{index}.stage = {name!r}: unknown; expected one of "
                              f"{sorted(PAPER_STAGES)} (the paper's stages, mapper_pbt.config.PAPER_STAGES)")
        named = PAPER_STAGES[name].model_dump(exclude_defaults=True)
        stages[index] = deep_merge(named, {key: value for key, value in entry.items() if key != "stage"})


def read_preset(path: str | Path) -> dict[str, Any]:
    """A preset's tree before validation: its ``extends`` chain merged (:func:`deep_merge`, the file itself
    on top) and its named stages (``- stage: stage1``) written out, so it holds neither key; a cycle or a
    missing file is a one-line ConfigError."""
    path = Path(path)
    tree = _extended(path, (path,))
    _named_stages(tree, f"config file {str(path)!r}")
    return tree


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Load a Config from a YAML preset (:func:`read_preset`; the defaults when ``path`` is None) plus
    overrides."""
    tree: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        source = str(path)
        tree = read_preset(path)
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
