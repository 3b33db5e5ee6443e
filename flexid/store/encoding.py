"""Hashing and JSON encoding of artifacts: sha256 of files, canonical JSON, atomic small writes."""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from pathlib import Path
from typing import Any

import orjson

_hash_cache: dict[tuple[str, int, int], str] = {}


def sha256_file(path: Path) -> str:
    """sha256 of a file's bytes, cached on (path, mtime, size) within the process."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    cached = _hash_cache.get(key)
    if cached is None:
        with open(path, "rb") as f:
            cached = _hash_cache[key] = hashlib.file_digest(f, "sha256").hexdigest()
    return cached


def to_json_bytes(obj: Any) -> bytes:
    """Canonical JSON (sorted keys, indented) for artifacts people read and diff; a non-finite float is
    null ("inf" strings would break numeric typing in pandas and MATLAB's ``jsondecode``), with an
    explicit status beside it (``stable``, ``diverged``, ``settled`` ...). A document
    (:mod:`flexid.documents`) is written with the keys it was built with."""
    from pydantic import BaseModel

    if isinstance(obj, BaseModel):
        obj = obj.model_dump(exclude_unset=True)
    return json.dumps(json_safe(obj), indent=2, sort_keys=True, ensure_ascii=False).encode() + b"\n"


def json_safe(obj: Any) -> Any:
    """``obj`` as JSON types: arrays as lists, numpy scalars as Python ones, a non-finite float as None."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):
        return json_safe(obj.tolist())  # a list of Python numbers, or a Python scalar (float, int, bool, complex)
    if isinstance(obj, float):
        return obj if obj - obj == 0 else None  # inf - inf and nan - nan are nan
    if isinstance(obj, complex):  # each part as a float: a non-finite one is None, as JSON has no Infinity
        return {"re": json_safe(obj.real), "im": json_safe(obj.imag)}
    return obj


def from_json_float(v: Any) -> float:
    """A JSON number of an artifact as a float; null (a non-finite value) becomes nan."""
    return float("nan") if v is None else float(v)


#: glob of the temporary names :func:`atomic_write_bytes` writes through
TEMP_GLOB = ".*.tmp-*"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder (so os.replace is atomic;
    the suffix kept so tools infer the format)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{secrets.token_hex(4)}{path.suffix}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def parameters_sha256(params: dict) -> str:
    return hashlib.sha256(orjson.dumps(params, option=orjson.OPT_SORT_KEYS)).hexdigest()
