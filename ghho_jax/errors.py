"""Input validation shared by every module.

Every bad input raises :class:`InputError` (a ``ValueError``) whose message names the field and the
value, so the CLI can print it in one line and exit with code 2.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


class InputError(ValueError):
    """A bad input: the message names the field and the offending value."""

    def __init__(self, field: str, value: Any, why: str):
        self.field = field
        self.value = value
        self.why = why
        super().__init__(f"{field}={_short(value)}: {why}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_number(field: str, value: Any, *, positive: bool = False, nonnegative: bool = False,
                 integer: bool = False, minimum: float | None = None,
                 maximum: float | None = None) -> float:
    """Return ``value`` as a float (or int) after checking it is finite and in range."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise InputError(field, value, "must be a number") from None
    if not math.isfinite(float(value)):
        raise InputError(field, value, "must be finite (not NaN or inf)")
    if integer:
        if float(value) != int(value):
            raise InputError(field, value, "must be an integer")
        value = int(value)
    if positive and not value > 0:
        raise InputError(field, value, "must be > 0")
    if nonnegative and not value >= 0:
        raise InputError(field, value, "must be >= 0")
    if minimum is not None and value < minimum:
        raise InputError(field, value, f"must be >= {minimum}")
    if maximum is not None and value > maximum:
        raise InputError(field, value, f"must be <= {maximum}")
    return value


def check_point(field: str, value: Any) -> tuple[float, float]:
    """A 2-vector of finite numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be two numbers (x, y)") from None
    if arr.shape != (2,):
        raise InputError(field, value, "must be two numbers (x, y)")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, value, "must be finite (not NaN or inf)")
    return float(arr[0]), float(arr[1])


def check_json_object(field: str, text: str) -> dict[str, Any]:
    """``text`` parsed as a JSON object (a command-line argument of config overrides)."""
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(field, text, f"not JSON: {err}") from None
    if not isinstance(value, dict):
        raise InputError(field, text, "must be a JSON object")
    return value


def exit_with_one_line_errors(main: Any) -> None:
    """Run a script's ``main()`` and exit with its code; an :class:`InputError` (bad input)
    ends instead in one ``error: ...`` line on stderr and exit code 2, not a traceback."""
    import sys

    try:
        code = main()
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    raise SystemExit(code)
