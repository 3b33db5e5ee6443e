"""Exceptions that carry a user-facing message and an exit code, and the wording of a pydantic error in them.

A :class:`UserError` is printed without a traceback and exits with code 2 (bad usage,
bad config, missing/stale/corrupt input). Anything else is an internal failure (exit 1).
:func:`error_location` and :func:`requirement` say a pydantic error without pydantic's vocabulary,
for a config (:mod:`flexid.settings`) and an artifact (:mod:`flexid.store.documents`) alike.
"""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input; the message says what to do about it."""

    exit_code = 2


class ConfigError(UserError):
    """The config file is unreadable or invalid."""


class UpstreamError(UserError):
    """An upstream artifact is missing, stale or corrupt.

    Parameters
    ----------
    message : str
        What is wrong.
    command : str, optional
        The command that (re)creates the artifact; appended as a hint.
    """

    def __init__(self, message: str, command: str | None = None):
        self.command = command
        if command:
            message = f"{message}\n  run first: {command}"
        super().__init__(message)


class DataError(UserError):
    """Input data that the numerical core refuses (NaN, too short, constant...)."""


def error_location(loc: tuple) -> str:
    """A pydantic error location as the key path a user reads: ``simulate.torque[1]`` (``<root>``: the top)."""
    return "".join(f"[{item}]" if isinstance(item, int) else f".{item}" for item in loc).removeprefix(".") or "<root>"


#: the phrase of each pydantic error type whose limit is in the error's ``ctx`` (its numbers as ``%g``)
_LIMITS = {"greater_than_equal": "≥ {ge}", "greater_than": "> {gt}", "less_than_equal": "≤ {le}", "less_than": "< {lt}",
           "string_too_long": "at most {max_length} characters",
           "string_too_short": "a string of at least {min_length} character(s)", "string_pattern_mismatch": "a string matching {pattern}",
           "too_long": "a list of at most {max_length} items", "too_short": "a list of at least {min_length} items"}
_KINDS = {"int_type": "an integer", "int_from_float": "an integer", "float_type": "a number", "string_type": "a string",
          "bool_type": "true or false", "list_type": "a list", "tuple_type": "a list", "dict_type": "a mapping",
          "model_type": "a mapping", "model_attributes_type": "a mapping", "none_required": "null"}


def requirement(err: dict, mapping: str = "a mapping") -> str:
    """What the value of a pydantic error ``err`` must be, as a phrase after "must be" (no pydantic vocabulary).

    ``mapping``: the word for a mapping (YAML's "a mapping"; a JSON artifact's "an object").
    """
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind in _LIMITS:
        return _LIMITS[kind].format(**{k: f"{v:g}" if isinstance(v, float) else str(v) for k, v in ctx.items()})
    if kind in _KINDS:
        return mapping if _KINDS[kind] == "a mapping" else _KINDS[kind]
    if kind == "literal_error":
        expected = str(ctx.get("expected", ""))
        return ("one of " + expected) if " or " in expected else expected
    return err["msg"].removeprefix("Value error, ").removeprefix("Input should be ")
