"""Reading a JSON artifact as its document (:mod:`flexid.documents`): :func:`read_document` returns the
parsed JSON and its validated model, so a file whose hash matches its manifest but whose content is wrong
(edited by hand, written by another tool) is an error naming the file and the key, exit 2, and never a
crash deep in the numerics. The stages (``ctx.read_document``), ``flexid.api`` and ``flexid show`` read so.
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel, ValidationError

from flexid.documents import parse_document
from flexid.errors import UpstreamError, error_location, requirement


def read_document(path: Path, stage: str, key: str, command: str | None, shown: Path | None = None,
                  missing: type[UpstreamError] = UpstreamError) -> tuple[dict, BaseModel | None]:
    """``(doc, model)`` of the JSON artifact ``key`` of ``stage`` at ``path``: the parsed JSON and its model.

    A missing file raises ``missing`` (an :class:`UpstreamError` subclass), unreadable, corrupt or
    invalid content an :class:`UpstreamError`: each names the file (``shown``, default ``path``),
    the key and ``command``, the command that recreates it.
    """
    shown = shown or path
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        why = f"removed since {stage} ran" if (path.parent / "manifest.json").is_file() else f"{stage} has not run"
        raise missing(f"{shown}: missing ({why})", command) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UpstreamError(f"{shown}: corrupt JSON ({exc})", command) from None
    if not isinstance(doc, dict):
        raise UpstreamError(f"{shown}: expected a JSON object, got {type(doc).__name__}", command)
    try:
        return doc, parse_document(stage, key, doc)
    except ValidationError as exc:  # a line per offending key in the config's words (flexid.errors)
        problems = []  # e.g. "a[1]: must be ≤ 1e+15, got 1e+308"
        for err in exc.errors(include_url=False):
            where = error_location(err["loc"])
            if err["type"] == "missing":
                problems.append(f"{where}: required key is missing")
            elif err["type"] == "value_error":
                problems.append(f"{where}: {err['msg'].removeprefix('Value error, ')}")
            else:
                problems.append(f"{where}: must be {requirement(err, mapping='an object')}, got {err.get('input')!r}")
        shown_lines = problems[:10] + ([f"… and {len(problems) - 10} more"] if len(problems) > 10 else [])
        raise UpstreamError(f"{shown}: unexpected content\n  " + "\n  ".join(shown_lines), command) from None
