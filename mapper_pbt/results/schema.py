"""The schema of every table a run writes (:data:`TABLES`: columns, types, partitioning) and the checks of a
row against it (:func:`validate_rows`); no I/O. Part of :mod:`mapper_pbt.results.tables`, whose docstring
describes the tables, and which re-exports every public name."""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from ..errors import MapperError


class ResultsError(MapperError, ValueError):
    """A row does not match its table's schema, or a results directory cannot be used."""


_ARROW_TYPES = {
    "int64": pa.int64(),
    "float64": pa.float64(),
    "bool": pa.bool_(),
    "string": pa.string(),
    "timestamp": pa.timestamp("us", tz="UTC"),
}
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


@dataclass(frozen=True)
class Column:
    """One column: ``required`` columns (the contract) must be present in every appended row; optional
    ones may be left out (stored as null). ``nullable`` says whether ``None`` is a valid value."""

    name: str
    kind: str  # a key of _ARROW_TYPES
    required: bool = True
    nullable: bool = False
    doc: str = ""

    @property
    def arrow_type(self) -> pa.DataType:
        return _ARROW_TYPES[self.kind]


def _c(name: str, kind: str, doc: str = "", nullable: bool = False) -> Column:
    return Column(name, kind, required=True, nullable=nullable, doc=doc)


def _o(name: str, kind: str, doc: str = "") -> Column:
    return Column(name, kind, required=False, nullable=True, doc=doc)


@dataclass(frozen=True)
class TableSpec:
    """A table: its columns in order, the partition column (None: unpartitioned) and the sort order
    :func:`read` returns rows in."""

    name: str
    columns: tuple[Column, ...]
    partition: str | None
    sort_keys: tuple[str, ...]

    @property
    def column_names(self) -> list[str]:
        return [c.name for c in self.columns]

    def column(self, name: str) -> Column:
        for column in self.columns:
            if column.name == name:
                return column
        raise KeyError(name)

    @property
    def schema(self) -> pa.Schema:
        """The full schema, partition column included."""
        return pa.schema([pa.field(c.name, c.arrow_type, nullable=c.nullable) for c in self.columns])

    @property
    def file_schema(self) -> pa.Schema:
        """The schema inside each file: the partition column lives in the directory name."""
        return pa.schema([f for f in self.schema if f.name != self.partition])


EPISODES = TableSpec("episodes", (
    _c("run_id", "string"),
    _c("stage", "string", "curriculum stage name"),
    _c("generation", "int64", "0-based generation (selection round)"),
    _c("member_id", "int64"),
    _c("episode", "int64", "the member's episode counter, over the whole run"),
    _c("return", "float64", "undiscounted return, summed over the member's agents, mean per agent"),
    _c("success_rate", "float64", "share of agents on their goal at the episode's end"),
    _c("all_success", "bool", "every agent reached its goal"),
    _c("collision_rate", "float64", "share of agents with at least one collision"),
    _c("steps", "int64", "episode length in steps"),
    _c("env_steps", "int64", "the member's agent-steps so far, over the whole run"),
    _c("wall_time_s", "float64", "seconds since the run started"),
    _o("reached_goal", "int64", "agents on their goal at the end"),
    _o("collisions_static", "int64"),
    _o("collisions_agent", "int64"),
    _o("collisions_dynamic", "int64"),
    _o("makespan", "int64", "step at which the last agent arrived; null unless all_success"),
    _o("extra_time_ratio", "float64", "mean over arrived agents of (steps - A* length) / A* length"),
    _o("num_agents", "int64"),
    _o("num_dynamic", "int64"),
    _o("map", "string", "the map the episode was played on, by the identity that rebuilds it (map_source): a "
       "bundled name or .map path, a generate: spec with &seed=N (maps.load_map, `maps generate`), a random "
       "map's name random_HxW_DENSITY_SEED"),
    _o("own_success_rate", "float64", "share of the member's own agents on their goal (shared, mixed: the "
       "member's slots; self: every agent)"),
    _o("dynamic_stuck", "int64", "dynamic obstacles that had not moved for 50 steps at the episode's end"),
    _o("discounted_return", "float64", "sum_t gamma^t r_t (gamma = a2c.gamma, t from the episode's first step), "
       "mean over the member's agents: Algorithm 1's R, what evolution.fitness = discounted_return ranks"),
), partition="generation", sort_keys=("generation", "member_id", "episode"))

UPDATES = TableSpec("updates", (
    _c("run_id", "string"),
    _c("generation", "int64"),
    _c("member_id", "int64"),
    _c("update", "int64", "the member's update counter, over the whole run"),
    _c("policy_loss", "float64"),
    _c("value_loss", "float64", "mean (R - V)^2 over active samples, before value_coef"),
    _c("entropy", "float64", "mean policy entropy over active samples (nats)"),
    _c("grad_norm", "float64", "global gradient norm before clipping"),
    _c("samples_per_s", "float64"),
    _o("stage", "string"),
    _o("samples", "int64", "active agent-steps in the batch"),
    _o("return_mean", "float64"),
    _o("value_mean", "float64"),
    _o("update_s", "float64"),
    _o("skipped", "bool", "the update was skipped (no active sample or a non-finite gradient)"),
    _o("env_steps", "int64"),
    _o("wall_time_s", "float64"),
    _o("policy_lag", "int64", "shared: the most updates any member's acting weights were behind its learner "
       "when these samples were taken (0 = every agent acted with its member's latest weights)"),
    _o("weight_installs", "int64", "shared: other members' weights (a version new to this generation) that this "
       "member's own worlds installed for this round (its host set's: A - 1 when the worlds draw their members)"),
    _o("weight_bytes", "int64", "shared: the bytes of those weights"),
    _o("piece_bytes", "int64", "shared: the bytes of the rollout pieces this update took from other members' "
       "worlds (batches through the object store)"),
), partition="generation", sort_keys=("generation", "member_id", "update"))

SELECTION = TableSpec("selection", (
    _c("run_id", "string"),
    _c("generation", "int64"),
    _c("member_id", "int64"),
    _c("accumulated_return", "float64", "R_i over the generation's K episodes"),
    _c("normalized_return", "float64", "R_bar_i = R_i / (R_max - R_min); 0 when R_max == R_min"),
    _c("p_replace", "float64", "p_i = 1 - exp(eta (R_bar_i - R_bar_j))"),
    _c("draw", "float64", "m_i ~ U[0, 1)"),
    _c("replaced", "bool", "m_i < p_i: the member took the best member's weights"),
    _c("source_member_id", "int64", "whose weights the member holds after selection"),
    _c("best_member_id", "int64", "j"),
    _c("selection_s", "float64", "seconds spent deciding"),
    _c("copy_s", "float64", "seconds spent copying weights"),
    _o("stage", "string"),
    _o("eta", "float64"),
    _o("fitness", "float64", "what was ranked (evolution.fitness): R_i, the mean success, or success + tie-break"),
    _o("fitness_kind", "string", "evolution.fitness: return, success or success_return"),
    _o("hp_lr", "float64", "the learning rate the member trained with in this generation"),
    _o("hp_entropy_coef", "float64", "its entropy weight"),
    _o("hp_collision_static", "float64", "its static-collision penalty (the reward it learnt from)"),
    _o("hp_collision_agent", "float64", "its agent-collision penalty"),
    _o("hp_collision_dynamic", "float64", "its dynamic-obstacle-collision penalty"),
    _o("explore", "string", "evolution.explore: what the replaced member takes into the next generation "
       "(the winner's values, each resampled or multiplied); null when not explored"),
), partition="generation", sort_keys=("generation", "member_id"))

RUN = TableSpec("run", (
    _c("run_id", "string"),
    _c("config_json", "string", "the validated Config as JSON"),
    _c("git_revision", "string", "null outside a git checkout", nullable=True),
    _c("package_versions_json", "string"),
    _c("start_time", "timestamp"),
    _c("end_time", "timestamp", "null while running", nullable=True),
    _c("status", "string", "running, completed, failed, stopped"),
    _o("init_from_json", "string", "train --init-from: where the initial weights came from (JSON)"),
    _o("budget_json", "string", "agent-steps, generations, wall time and machines of the run (JSON), at its end"),
), partition=None, sort_keys=())

EVAL = TableSpec("eval", (
    _c("run_id", "string"),
    _c("method", "string", "mapper, lra_star, primal_star, ..."),
    _c("suite", "string"),
    _c("setting", "string", "the partition: a name for one (map, agents, dynamic) cell of a sweep"),
    _c("map", "string"),
    _c("num_agents", "int64"),
    _c("num_dynamic", "int64"),
    _c("seed", "int64"),
    _c("episode", "int64"),
    _c("success_rate", "float64", nullable=True),
    _c("all_success", "bool", nullable=True),
    _c("collision_rate", "float64", nullable=True),
    _c("collisions_static", "int64", nullable=True),
    _c("collisions_agent", "int64", nullable=True),
    _c("collisions_dynamic", "int64", nullable=True),
    _c("makespan", "int64", "null unless all agents arrived", nullable=True),
    _c("sum_of_costs", "float64", nullable=True),
    _c("extra_time_ratio", "float64", nullable=True),
    _c("step_time_ms", "float64", "mean decision time per step", nullable=True),
    _c("status", "string", "ok, or failed (the episode raised; see error)"),
    _c("error", "string", "the error message when status is failed", nullable=True),
    _o("checkpoint", "string"),
    _o("steps", "int64"),
    _o("acting", "string", "a learned policy's actions: sampled (the default) or greedy; null for planners"),
    _o("weights_digest", "string", "a learned policy's parameters, sha256 (policy_io.weights_digest); null for "
       "planners and for rows written before it existed"),
    _o("acting_override", "string", "where the policy acted otherwise than it was trained (eval --act, or a "
       "labelled variant such as mapper-general): 'field=value, ...'; null: it acted as trained"),
), partition="setting",
   sort_keys=("setting", "method", "map", "num_agents", "num_dynamic", "seed", "episode"))

#: Every table by name; the only place a column is declared.
ALERTS = TableSpec("alerts", (
    _c("run_id", "string"),
    _c("generation", "int64", "the generation at the end of the window"),
    _c("member_id", "int64", "-1: the population's mean"),
    _c("kind", "string", "'reward hacking' (over run.alert_window) or 'slow reward hacking' (over twice it): "
       "return rose while success fell (mapper_pbt.population.alerts)"),
    _c("window", "int64", "generations compared (first half against second half)"),
    _c("return_change", "float64", "mean return, second half minus first half"),
    _c("success_change", "float64", "mean success, second half minus first half"),
    _c("message", "string"),
), partition="generation", sort_keys=("generation", "member_id"))

TABLES: dict[str, TableSpec] = {spec.name: spec for spec in (EPISODES, UPDATES, SELECTION, RUN, EVAL, ALERTS)}
GENERATION_TABLES = tuple(name for name, spec in TABLES.items() if spec.partition == "generation")


def _spec(table: str) -> TableSpec:
    try:
        return TABLES[table]
    except KeyError:
        raise ResultsError(f"results table {table!r}: unknown; expected one of {sorted(TABLES)}") from None


def _conform(spec: TableSpec, column: Column, value: Any, where: str) -> Any:
    """The value as the Python type arrow stores for ``column``, or a ResultsError naming it."""
    def fail(expected: str) -> ResultsError:
        return ResultsError(f"results table {spec.name!r}, {where}: column {column.name!r} = {value!r} "
                            f"({type(value).__name__}): expected {expected}")

    if value is None or (column.kind != "float64" and isinstance(value, float) and math.isnan(value)):
        if column.nullable:
            return None
        raise fail(f"a value of type {column.kind} (the column is not nullable)")
    kind = column.kind
    if kind == "int64":
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise fail("an integer")
        value = int(value)
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise fail("an integer within int64")
        return value
    if kind == "float64":
        is_number = isinstance(value, int | float | np.integer | np.floating)
        if isinstance(value, bool | np.bool_) or not is_number:
            raise fail("a number")
        return float(value)
    if kind == "bool":
        if not isinstance(value, bool | np.bool_):
            raise fail("a bool")
        return bool(value)
    if kind == "string":
        if not isinstance(value, str):
            raise fail("a str")
        return value
    if kind == "timestamp":
        if not isinstance(value, dt.datetime) or value.tzinfo is None or value.utcoffset() is None:
            raise fail("a timezone-aware datetime")
        return value.astimezone(dt.UTC)
    raise AssertionError(f"unknown column kind {kind!r}")  # a bug in a TableSpec above, not user input


def validate_rows(table: str, rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Check rows against ``table``'s schema and return them conformed (every column present, optional
    ones filled with None). A missing required column, an unknown column or a value of the wrong type
    raises :class:`ResultsError` naming the table, the row, the column and the value."""
    spec = _spec(table)
    known = set(spec.column_names)
    out = []
    for index, row in enumerate(rows):
        unknown = sorted(set(row) - known)
        if unknown:
            shown = ", ".join(f"{name!r} = {row[name]!r}" for name in unknown)
            raise ResultsError(f"results table {table!r}, row {index}: unknown column {shown}; expected "
                               f"columns of {spec.column_names}")
        conformed = {}
        for column in spec.columns:
            if column.name not in row:
                if column.required:
                    raise ResultsError(f"results table {table!r}, row {index}: column {column.name!r} "
                                       "missing")
                conformed[column.name] = None
            else:
                conformed[column.name] = _conform(spec, column, row[column.name], f"row {index}")
        if spec.partition is not None:
            value = conformed[spec.partition]
            if (isinstance(value, int) and value < 0) or (isinstance(value, str) and not value):
                raise ResultsError(f"results table {table!r}, row {index}: partition column "
                                   f"{spec.partition!r} = {value!r}: expected >= 0 or a non-empty name")
        out.append(conformed)
    return out


def row_values(table: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` that are columns of ``table`` (a learner's statistics, say, of which the
    ``updates`` table keeps its own columns); other keys are left out."""
    spec = _spec(table)
    return {name: values[name] for name in spec.column_names if name in values}


def failed_eval_row(identity: Mapping[str, Any], error: str) -> dict[str, Any]:
    """An ``eval`` row for an episode that raised: ``identity`` (which episode: run, method, suite, setting,
    map, agents, seed, episode, ...) with status 'failed', the error message (at most 2,000 characters) and
    every measured column null."""
    known = set(EVAL.column_names)
    unknown = sorted(set(identity) - known)
    if unknown:
        raise ResultsError(f"results table 'eval': failed row: unknown column(s) {unknown}; expected columns of "
                           f"{EVAL.column_names}")
    measured = {c.name: None for c in EVAL.columns if c.nullable and c.name not in identity}
    return {**measured, **identity, "status": "failed", "error": str(error)[:2000]}


def empty_frame(table: str) -> pd.DataFrame:
    """A frame with ``table``'s columns and dtypes and no rows."""
    return _to_pandas(_spec(table), _spec(table).schema.empty_table())


def _to_pandas(spec: TableSpec, table: pa.Table) -> pd.DataFrame:
    frame = table.select(spec.column_names).to_pandas()
    for column in spec.columns:
        # Fixed dtypes whatever the data: nullable ints and bools would otherwise turn float or object
        # depending on whether a null happens to be present.
        if column.kind == "int64":
            frame[column.name] = frame[column.name].astype("Int64" if column.nullable else "int64")
        elif column.kind == "bool":
            frame[column.name] = frame[column.name].astype("boolean" if column.nullable else "bool")
        elif column.kind == "float64":
            frame[column.name] = frame[column.name].astype("float64")
    return frame
