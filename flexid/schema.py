"""The base model of every config section (a leaf module: the core's settings models use it too).

Unknown keys are errors, values are immutable, finite and strictly typed.

Strict typing (``ConfigDict(strict=True)``) applies to every key of every section, including keys
added later: a quoted number is a string and is rejected where a number is expected, ``true`` is
not a number, ``0``/``"off"`` are not booleans. A float key still takes an integer (``density:
2710``). YAML has no tuples, so a YAML list given for a tuple-typed key (a ``[low, high]``
interval) is turned into a tuple before the strict check; its items are then checked strictly.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import AfterValidator, BaseModel, ConfigDict, model_validator


def _is_tuple_type(annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if origin is tuple:
        return True
    if origin is typing.Annotated:
        return _is_tuple_type(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return any(_is_tuple_type(a) for a in typing.get_args(annotation))
    return False


class Section(BaseModel):
    # allow_inf_nan=False: YAML's .inf/.nan would otherwise pass every bound check.
    # defer_build: a section's own validator is built on its first direct use; a config is validated by the
    # root model (flexid.settings.Config, built at import with every section's schema in it), so a command
    # does not compile each section's validator once more on its own (0.02 s, docs/performance.md)
    model_config = ConfigDict(defer_build=True, extra="forbid", frozen=True, validate_default=True,
                              allow_inf_nan=False, strict=True)

    @model_validator(mode="before")
    @classmethod
    def _yaml_lists_to_tuples(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        tuples = {}
        for name, info in cls.model_fields.items():
            key = info.alias or name
            if isinstance(data.get(key), list) and _is_tuple_type(info.annotation):
                tuples[key] = tuple(data[key])
        return {**data, **tuples} if tuples else data


#: reasons shared by the optimisers' caps
EACH_ONE_COSTS = "each one costs a closed-loop simulation per generation"
EVERY_GENERATION = "run time grows with every generation"


def cap(limit: int | float, reason: str) -> AfterValidator:
    """An upper bound on a size that drives run time or memory, with the reason in the message.

    Use as ``Annotated[int, cap(10_000, "each one costs ...")]``; the message reads
    ``must be ≤ 10000 (<reason>), got 20000``.
    """

    def check(v):
        if v > limit:
            raise ValueError(f"must be ≤ {limit:g} ({reason})")
        return v

    return AfterValidator(check)
