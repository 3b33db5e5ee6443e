"""The base model of every config section (a leaf module: the core's settings models use it too)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A config section: unknown keys are errors, values are immutable and finite."""

    # allow_inf_nan=False: YAML's .inf/.nan would otherwise pass every bound check
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)
