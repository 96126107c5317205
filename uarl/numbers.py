"""Strict number types for every parameter (config sections, estimator parameters, reward coefficients).

Booleans are not numbers, strings are not numbers (``"0.1"`` is refused, not converted),
integers are integers (``20.0`` is refused for an integer), numpy scalars are welcome, reals are finite.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field


def _number(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        raise ValueError("a number is needed, not a boolean")
    if isinstance(v, (str, bytes)):
        raise ValueError("a number is needed, not a string")
    if isinstance(v, np.generic):
        return v.item()
    return v


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be finite")
    return v


def _integer(v: Any) -> Any:
    v = _number(v)
    if isinstance(v, float):  # 20.0 is not an integer parameter's value (pydantic's lax mode would take it)
        raise ValueError(f"an integer is needed, not the float {v!r}")
    return v


Real = Annotated[float, BeforeValidator(_number), AfterValidator(_finite)]
Int = Annotated[int, BeforeValidator(_integer)]
PosReal = Annotated[Real, Field(gt=0)]
NonNegReal = Annotated[Real, Field(ge=0)]
Prob = Annotated[Real, Field(ge=0, le=1)]
DropoutP = Annotated[Real, Field(ge=0, lt=1)]
PosInt = Annotated[Int, Field(ge=1)]
NonNegInt = Annotated[Int, Field(ge=0)]
