"""Sweep files and their grids: expansion into points, readable file-safe point ids, and the
point configs (the base config with the grid values put in, validated like any config).

A sweep file (docs/contract.md §2.1) is::

    name: payload                 # optional; default: the sweep file's stem
    base: ../recommended.yaml     # the config every point starts from, relative to this file
    overrides:                    # optional: dotted config keys -> one value, for every point
      tune.optimizers: [ga, pso, de]
    grid:                         # dotted config keys -> the values to try (the product is swept)
      seed: [1, 2, 3]
      simulate.payload_mass: [0.0, 0.02]
    cross_evaluate: false         # optional: every tuned controller on every point's FD beam

A base config with an ``ingest`` section (a recording) sweeps like any other: its recordings'
relative paths are made absolute against the base config's folder (overrides' and grid values'
against the sweep file's), since each point's config is written into the sweep folder. It has no
FD beam, so ``cross_evaluate: true`` is refused.

Pure apart from :func:`load_sweep` reading the two files: no dask, no run folders.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson
import yaml
from pydantic import BaseModel

from flexid.errors import ConfigError
from flexid.settings import (
    NAME_MAX_LENGTH,
    NAME_PATTERN,
    annotation_models,
    config_model,
    parse_yaml,
    read_text_file,
    validate_config,
)
from flexid.text import format_value

SWEEP_KEYS = ("name", "base", "overrides", "grid", "cross_evaluate")
#: characters a point id keeps; everything else becomes "_"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.,=+-]")
#: longest point id (it is the point's run name)
MAX_ID = NAME_MAX_LENGTH
#: most points a sweep may have: each is a full run (the recommended config's takes about a minute on one
#: core), and every point's config is validated before the first one starts (about 1 ms each)
MAX_POINTS = 1000


@dataclass(frozen=True)
class Point:
    """One grid point: its values (grid order), its id and its config (``None`` if invalid).

    Attributes
    ----------
    values : dict
        Dotted key -> value, in the sweep file's grid order.
    id : str
        The run folder name, e.g. ``seed=3,simulate.payload_mass=0.02``.
    data : dict
        The point's config mapping (base with the values put in, ``name`` = ``id``).
    error : str or None
        The one-line validation message if the point's config is invalid.
    """

    values: dict
    id: str
    data: dict
    error: str | None

    @property
    def config_text(self) -> str:
        """The point's config as YAML (keys in the base's order)."""
        return yaml.safe_dump(self.data, sort_keys=False, allow_unicode=True, width=120)


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep file."""

    path: Path
    name: str
    base: Path
    overrides: dict
    grid: dict
    cross_evaluate: bool
    points: tuple[Point, ...]

    @property
    def keys(self) -> list[str]:
        return list(self.grid)


def one_line(message: str) -> str:
    """A multi-line error message on one line (``"; "`` between its lines)."""
    return "; ".join(part.strip() for part in str(message).splitlines() if part.strip())


def check_key(key: str, source: str, section: str = "grid") -> None:
    """Raise :class:`ConfigError` unless ``key`` (dotted) names a config key.

    Parameters
    ----------
    key : str
        E.g. ``simulate.payload_mass`` or ``tune.ga.population``.
    source : str
        The sweep file, for the message.
    section : str
        The sweep file's section that holds the key (``grid`` or ``overrides``), for the message.
    """
    if not isinstance(key, str):
        raise ConfigError(f"{source}: {section}: keys must be dotted config keys, got {key!r}")
    if key == "name":
        raise ConfigError(f"{source}: {section}.name: the sweep names each point's run itself; 'name' cannot be set")
    models: list[type[BaseModel]] | None = [config_model()]
    done: list[str] = []
    for part in key.split("."):
        if models is None:  # inside a free mapping (e.g. tune.variants): any key
            return
        fields = {n: f for m in reversed(models) for n, f in m.model_fields.items()}  # a name's first model wins
        if part not in fields:
            where = ".".join(done) or "the top level"
            allowed = ", ".join(sorted(fields)) or "none (it is a value, not a section)"
            raise ConfigError(
                f"{source}: {section}.{key}: unknown config key '{part}' in {where} (allowed: {allowed})"
            )
        done.append(part)
        models = annotation_models(fields[part].annotation)
        if models == [] and len(done) < len(key.split(".")):
            raise ConfigError(f"{source}: {section}.{key}: '{'.'.join(done)}' is a value, not a section")


def set_dotted(data: dict, key: str, value: Any) -> dict:
    """A deep copy of ``data`` with ``key`` (dotted) set to ``value``; missing sections are created."""
    out = copy.deepcopy(data)
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[parts[-1]] = copy.deepcopy(value)
    return out


def point_ids(points: list[dict]) -> list[str]:
    """Readable, file-safe, unique ids for grid points (each a dotted key -> value mapping).

    ``key=value`` pairs in grid order joined by ``,``; characters other than letters, digits
    and ``_ . , = + -`` become ``_``. Ids that would still collide (values differing only in
    replaced characters) or exceed :data:`MAX_ID` characters get ``+`` and 8 hex digits of the
    sha256 of the exact values appended, so every id is unique and the same on every run.
    """
    raw = [_UNSAFE.sub("_", ",".join(f"{k}={format_value(v)}" for k, v in p.items())) for p in points]
    counts = Counter(raw)
    ids = []
    for r, p in zip(raw, points):
        if counts[r] > 1 or len(r) > MAX_ID:
            r = f"{r[: MAX_ID - 9]}+{hashlib.sha256(orjson.dumps(p, option=orjson.OPT_SORT_KEYS)).hexdigest()[:8]}"
        ids.append(r)
    return ids


def expand(grid: dict) -> list[dict]:
    """Every combination of the grid's values, the last key varying fastest."""
    return [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]


def _check_grid(grid: Any, source: str) -> dict:
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"{source}: grid: must be a non-empty mapping of dotted config keys to lists of values")
    for key, values in grid.items():
        check_key(key, source)
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: grid.{key}: must be a non-empty list of values, got {values!r}")
        seen = set()
        for v in values:
            canon = orjson.dumps(v, option=orjson.OPT_SORT_KEYS)
            if canon in seen:
                raise ConfigError(f"{source}: grid.{key}: the value {canon.decode()} is listed twice")
            seen.add(canon)
    count = math.prod(len(v) for v in grid.values())
    if count > MAX_POINTS:
        sizes = " × ".join(f"{len(v)} {k}" for k, v in grid.items())
        raise ConfigError(f"{source}: grid: {sizes} = {count} points; at most {MAX_POINTS} are allowed (each point is a "
                          f"full run: split the grid into several sweep files)")
    return grid


#: the sections of ``ingest`` that may name a recording file (``path``)
RECORDINGS = ("estimation", "validation")


def recordings_resolved(data: dict, folder: Path) -> dict:
    """``data`` with each relative ``ingest.<estimation|validation>.path`` made absolute against ``folder``.

    A point's config is written into the sweep folder, where the base's relative paths would
    name other files; an absolute path (or ``~/...``) is kept as written.
    """
    ingest = data.get("ingest")
    if not isinstance(ingest, dict):
        return data
    ingest = dict(ingest)
    for key in RECORDINGS:
        rec = ingest.get(key)
        if isinstance(rec, dict) and isinstance(rec.get("path"), str) and not Path(rec["path"]).expanduser().is_absolute():
            ingest[key] = {**rec, "path": str((folder / rec["path"]).resolve())}
    return {**data, "ingest": ingest}


def point_configs(base_data: dict, grid: dict, base_source: str, folder: Path) -> list[Point]:
    """The grid's points with their configs; a point whose config does not validate carries the message.

    ``folder``: where relative recording paths among the grid values are resolved (the sweep file's).
    """
    combos = expand(grid)
    points = []
    for values, pid in zip(combos, point_ids(combos)):
        data = dict(base_data)
        for key, value in values.items():
            data = set_dotted(data, key, value)
        data = recordings_resolved(data, folder)
        data = {"name": pid, **{k: v for k, v in data.items() if k != "name"}}
        error = None
        try:
            validate_config(data, f"{base_source} with {', '.join(f'{k}={format_value(v)}' for k, v in values.items())}")
        except ConfigError as exc:
            error = one_line(exc)
        points.append(Point(values=values, id=pid, data=data, error=error))
    return points


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file and its base config; raise :class:`ConfigError` (exit 2) on a bad sweep file.

    A point whose own config is invalid (a grid value out of range) does not fail the sweep:
    the point carries the message (:attr:`Point.error`) and fails alone.
    """
    path = Path(path)
    doc = parse_yaml(read_text_file(path, "sweep file"), str(path))
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: a sweep file is a mapping with keys {', '.join(SWEEP_KEYS)}")
    unknown = [k for k in doc if k not in SWEEP_KEYS]
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown key (allowed: {', '.join(SWEEP_KEYS)})")
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name):
        source = "" if "name" in doc else " (without a name key, the sweep file's stem; add name: to choose another)"
        raise ConfigError(f"{path}: name: must be letters, digits and _ . , = + - (not starting with . or -), "
                          f"got {name!r}{source}")
    base_rel = doc.get("base")
    if not isinstance(base_rel, str) or not base_rel:
        raise ConfigError(f"{path}: base: required, the path of the config every point starts from (relative to the sweep file)")
    cross = doc.get("cross_evaluate", False)
    if not isinstance(cross, bool):
        raise ConfigError(f"{path}: cross_evaluate: must be true or false, got {cross!r}")
    grid = _check_grid(doc.get("grid"), str(path))
    overrides = doc.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise ConfigError(f"{path}: overrides: must be a mapping of dotted config keys to one value each")
    for key in overrides:
        check_key(key, str(path), "overrides")
        if key in grid:
            raise ConfigError(f"{path}: overrides.{key}: also a grid key; give it in one place")
    base = (path.parent / base_rel)
    try:
        base_text = base.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: base: config file {base} not found (base is relative to the sweep file)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: base: cannot read {base}: {exc}") from None
    base_data = parse_yaml(base_text, str(base))
    if base_data is None:
        base_data = {}
    if not isinstance(base_data, dict):
        raise ConfigError(f"{base}: the top level must be a mapping of keys, got {type(base_data).__name__}")
    base_data = recordings_resolved(base_data, base.parent)
    for key, value in overrides.items():
        base_data = set_dotted(base_data, key, value)
    base_data = recordings_resolved(base_data, path.parent)
    where = f"{base} with the overrides of {path}" if overrides else str(base)
    validate_config({**base_data, "name": name}, where)  # a broken base fails the sweep, not every point
    if cross and base_data.get("ingest") is not None:
        raise ConfigError(f"{path}: cross_evaluate: true needs each point's FD beam (simulate), but {where} ingests a "
                          f"recording (no FD beam); remove cross_evaluate, or sweep a simulate config")
    return Sweep(path=path, name=name, base=base, overrides=overrides, grid=grid, cross_evaluate=cross,
                 points=tuple(point_configs(base_data, grid, where, path.parent)))
