"""What every section of a scenario shares: strict, frozen pydantic models, and the bounds of a
physical value."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
# Beyond these no road vehicle moves (540 km/h; 8 turns a second): a typo, not an impact.
SPEED_LIMIT_MPS = 150.0
YAW_RATE_LIMIT_RAD_S = 50.0


class Section(BaseModel):
    """A section of a scenario file: unknown keys, a value of the wrong type (a string for a
    number) and NaN or inf are refused; once validated it does not change."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


def names(presets: dict) -> str:
    """A preset table's names, for an error's "one of ..."."""
    return ", ".join(repr(k) for k in presets)
