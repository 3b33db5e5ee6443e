"""The ``export`` section: what ``flexid export`` needs beyond the identified model and the tuned gains."""

from __future__ import annotations

from typing import Optional

from pydantic import Field, field_validator

from flexid.settings.base import Section
from flexid.settings.simulate import MAX_TORQUE


class ExportConfig(Section):
    """Settings of the exported controller (controller.json, flexid_controller.h/.c)."""

    torque_limits: Optional[tuple[float, float]] = Field(
        None, description="the actuator's limits [min, max] in N m (a recording: its input channel's unit): the C "
                          "controller's step function clamps its output to them (controller.json 'saturation'); none: no "
                          "clamp unless FLEXID_U_MIN / FLEXID_U_MAX are defined when compiling")

    @field_validator("torque_limits")
    @classmethod
    def _limits(cls, v: Optional[tuple[float, float]]) -> Optional[tuple[float, float]]:
        if v is None:
            return v
        lo, hi = v
        # the plant input's unit: N m of hub torque, or a recording's input channel's (docs/recordings.md §5)
        if not lo < hi:
            raise ValueError(f"[min, max] with min < max (in the plant input's unit), got [{lo:g}, {hi:g}]")
        if max(abs(lo), abs(hi)) > MAX_TORQUE:
            raise ValueError(f"must be within ±{MAX_TORQUE:g} in the plant input's unit (N m of hub torque, or a "
                             f"recording's input channel's unit), got [{lo:g}, {hi:g}]")
        return v
