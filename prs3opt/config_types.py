"""The value types every configuration model is built of, and the models' base.

Numbers are strict: a boolean or a text is not a number, NaN and infinities are refused, a
count is a whole number, and durations lie within their budget (:mod:`prs3opt.budgets`).
:mod:`prs3opt.config` and the other file formats build their models of these and re-export
them.
"""

from __future__ import annotations

import math
import numbers
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
)
from pydantic_core import PydanticCustomError

from prs3opt.budgets import MAX_DURATION_S, MAX_NAME_LENGTH, MAX_TEXT_LENGTH
from prs3opt.safe_yaml import MAX_PATH_BYTES

__all__ = [
    "ConfigModel",
    "Number",
    "Count",
    "Flag",
    "Name",
    "Ref",
    "Text",
    "Expr",
    "Finite",
    "NonNegative",
    "Positive",
    "Duration",
    "TimeSpan",
    "Vec3",
    "ANKLE_REACH_MAX",
    "MISALIGNMENT_MAX",
    "Misalignment",
    "AnkleCoordinate",
    "as_number",
    "as_whole_number",
    "budget",
    "length_at_most",
    "where",
]


def _kind(v: Any) -> str:
    return {bool: "a boolean", str: "a text"}.get(type(v), type(v).__name__)


def as_number(v: Any) -> Any:
    """A finite float of a number (a boolean or a text is refused), for a BeforeValidator."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise PydanticCustomError("number_type", "Input should be a number, not {kind}",
                                  {"kind": _kind(v)})
    return float(v)


def as_whole_number(v: Any) -> Any:
    """An int of a whole number (2.0 is 2; 2.5, a boolean or a text is refused)."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise PydanticCustomError("int_type", "Input should be a whole number, not {kind}",
                                  {"kind": _kind(v)})
    if isinstance(v, numbers.Integral):
        return int(v)
    if not (math.isfinite(v) and float(v).is_integer()):
        raise PydanticCustomError("int_from_float", "Input should be a whole number")
    return int(v)


def _within_duration_budget(v: float) -> float:
    if v > MAX_DURATION_S:
        raise PydanticCustomError(
            "budget", f"{v:g} s is over the duration budget of {MAX_DURATION_S:g} s (2 h)")
    return v


def budget(name: str, lo: float, hi: float, unit: str = "") -> AfterValidator:
    """A validator that refuses a value outside [lo, hi], naming the budget
    (:mod:`prs3opt.budgets`): ``3 is outside the intervals budget of 10 .. 4000``."""
    u = f" {unit}" if unit else ""

    def check(v: float) -> float:
        if not lo <= v <= hi:
            raise PydanticCustomError(
                "budget", f"{v:g}{u} is outside the {name} budget of {lo:g} .. {hi:g}{u}")
        return v

    return AfterValidator(check)


#: A finite number (a boolean or a text is not one).
Number = Annotated[float, BeforeValidator(as_number), Field(allow_inf_nan=False)]
Finite = Number
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
#: A whole number (2.0 is accepted as 2; 2.5, a boolean or a text is refused).
Count = Annotated[int, BeforeValidator(as_whole_number)]
#: true or false only (not 1, not "yes").
Flag = Annotated[bool, Strict()]
#: A name: one line, at most MAX_NAME_LENGTH characters.
Name = Annotated[str, Strict(), Field(min_length=1, max_length=MAX_NAME_LENGTH,
                                      pattern=r"^[^\n\r\x00]*$")]
#: A file or a name under configs/ (robot:, patient:, session:, exercise:).
Ref = Annotated[str, Strict(), Field(min_length=1, max_length=MAX_PATH_BYTES)]
#: Free text, at most MAX_TEXT_LENGTH characters.
Text = Annotated[str, Strict(), Field(max_length=MAX_TEXT_LENGTH)]
#: A duration, s: positive, within the duration budget.
Duration = Annotated[Positive, AfterValidator(_within_duration_budget)]
#: A time span that may be zero (a rest, a hold, a fade), s, within the duration budget.
TimeSpan = Annotated[NonNegative, AfterValidator(_within_duration_budget)]
Vec3 = tuple[Finite, Finite, Finite]


def _expression_value(v: Any) -> Any:
    if isinstance(v, bool) or not isinstance(v, str | numbers.Real):
        raise PydanticCustomError("expression_type",
                                  "Input should be a number or an expression text, not {kind}",
                                  {"kind": _kind(v)})
    if isinstance(v, str):
        return v
    if not math.isfinite(v):
        raise PydanticCustomError("finite_number", "Input should be a finite number")
    return float(v)


#: A number or an expression of ``t`` (checked by :func:`prs3opt.expressions.check_expression`).
Expr = Annotated[str | float, BeforeValidator(_expression_value)]


class ConfigModel(BaseModel):
    """Base of every config model: frozen, unknown keys refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)


def where(info: ValidationInfo, field: str) -> str:
    """``file: key.path`` of a field being validated (for error messages)."""
    ctx = info.context or {}
    prefix = ctx.get("prefix", "")
    return f"{ctx.get('file', '<config>')}: {prefix}{field}"


#: Largest distance of the ankle centre from the platform centre a patient file may give, m:
#: a foot plate is some 0.3 m across and the ankle 8-10 cm above it, so 80 is a length in mm.
ANKLE_REACH_MAX = 0.3
#: Largest ankle misalignment limit, m: beyond it the limit bounds nothing (the platform is
#: 0.3 m across), so 20 is a length in mm.
MISALIGNMENT_MAX = 0.2


def length_at_most(limit: float, what: str) -> Any:
    """A validator that refuses a length above ``limit`` (m) as one in mm, with the hint
    ``did you mean 0.08 (80 mm)?``."""

    def check(v: float) -> float:
        if abs(v) > limit:
            raise PydanticCustomError(
                "length_unit", f"{v:g} m is not {what} (at most {limit:g} m); lengths here are"
                f" in m: did you mean {v / 1000:g} ({v:g} mm)?")
        return v

    return AfterValidator(check)


#: An ankle misalignment limit, m: positive, at most :data:`MISALIGNMENT_MAX`.
Misalignment = Annotated[Positive, length_at_most(MISALIGNMENT_MAX,
                                                   "an ankle misalignment limit")]
#: A coordinate of the ankle centre in the platform frame, m.
AnkleCoordinate = Annotated[Finite, length_at_most(ANKLE_REACH_MAX, "an ankle position")]
