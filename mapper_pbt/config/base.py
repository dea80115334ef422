"""The base of every config section (:class:`_Section`: frozen, no unknown keys, no NaN, integers in range)
and the fields removed from the tree (:data:`REMOVED_FIELDS`). Part of :mod:`mapper_pbt.config`."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, field_validator, model_validator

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




#: The section class of each top-level key of REMOVED_FIELDS (filled once the classes exist).
_SECTION_OF: dict[str, type[BaseModel]] = {}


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
