"""The run configuration: one YAML file, validated by pydantic v2, unknown keys rejected.

Each stage's section lives in its own module (``flexid.settings.simulate`` ...); this
module holds the root model and the loader that turns pydantic's errors into messages
naming the file, the dotted key path, the bad value and what is allowed.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError, create_model, model_validator

from flexid.control.cost import COSTS
from flexid.errors import ConfigError
from flexid.optim import OPTIMIZERS
from flexid.plant.excitation import EXCITATIONS
from flexid.settings.base import Section
from flexid.settings.evaluate import EvaluateConfig
from flexid.settings.identify import IdentifyConfig
from flexid.settings.simulate import SimulateConfig, simulate_model
from flexid.settings.tune import TuneConfig, tune_model

STAGES = ("simulate", "identify", "tune", "evaluate")


class Config(Section):
    """The whole run: a name, one seed, and a section per stage."""

    name: str | None = Field(
        None,
        pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$",  # no leading dot: ".." must not leave the runs folder
        description="run folder name under --runs-dir; defaults to the config file's stem",
    )
    seed: int = Field(1, ge=0, le=2**32 - 1, description="one seed drives every random choice of the run")
    simulate: SimulateConfig = Field(default_factory=SimulateConfig)
    identify: IdentifyConfig = Field(default_factory=IdentifyConfig)
    tune: TuneConfig = Field(default_factory=TuneConfig)
    evaluate: EvaluateConfig = Field(default_factory=EvaluateConfig)

    @model_validator(mode="after")
    def _validation_experiment(self) -> "Config":
        if self.identify.validation == "experiment" and self.simulate.validation is None:
            raise ValueError("identify.validation: 'experiment' needs a validation experiment, but simulate.validation "
                             "is not set (add simulate.validation {torque, duration}, or use identify.validation: split)")
        return self


def _registry_key() -> tuple[int, int, int]:
    return (EXCITATIONS.version, COSTS.version, OPTIMIZERS.version)


_MODEL: dict[str, object] = {"key": _registry_key(), "model": Config}


def config_model() -> type[Config]:
    """The root model for what the registries hold now.

    ``Config`` itself is built for the built-in excitations, costs and optimisers; after a
    registration (an excitation, cost or optimiser added from outside the package) the model
    is rebuilt once, so the new names validate like the built-in ones.
    """
    key = _registry_key()
    if _MODEL["key"] != key:
        sim, tune = simulate_model(), tune_model()
        _MODEL["model"] = create_model(
            "Config", __base__=Config, __module__=__name__,
            simulate=(sim, Field(default_factory=sim)), tune=(tune, Field(default_factory=tune)),
        )
        _MODEL["key"] = key
    return _MODEL["model"]  # type: ignore[return-value]


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``71e9`` and ``1e6`` as floats (YAML 1.2 style).

    PyYAML follows YAML 1.1, where a float needs a dot and a signed exponent, so ``1e6``
    would arrive as the string "1e6".
    """


_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def parse_yaml(text: str, source: str = "<config>") -> Any:
    """Parse YAML text with the project's number rules; errors name ``source``."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None


def _format_location(loc: tuple) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "<root>"


def _format_error(err: dict) -> str:
    # pydantic appends the union/tag branch names to loc; keep only the user's keys
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("function-", "tagged-union"))))
    # the excitation union's branch tag (simulate.torque.<kind>.field): keep only the user's keys
    loc = tuple(p for i, p in enumerate(loc) if not (i and loc[i - 1] == "torque" and p in EXCITATIONS))
    where = _format_location(loc)
    kind = err["type"]
    value = err.get("input")
    if kind == "extra_forbidden":
        return f"{where}: unknown key (check the spelling; see configs/paper.yaml for every key)"
    if kind == "missing":
        return f"{where}: required key is missing"
    msg = err["msg"]
    ctx = err.get("ctx") or {}
    bounds = {"greater_than_equal": "≥ {ge}", "greater_than": "> {gt}", "less_than_equal": "≤ {le}", "less_than": "< {lt}"}
    if kind in bounds:
        msg = "must be " + bounds[kind].format(**ctx)
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    if isinstance(value, dict):  # a cross-field check: the message names the keys itself
        return f"{where}: {msg}"
    return f"{where}: {msg}, got {value!r}"


def validate_config(data: Any, source: str = "<config>") -> Config:
    """Validate a parsed mapping; raise :class:`ConfigError` listing every problem."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of keys, got {type(data).__name__}")
    try:
        return config_model().model_validate(data)
    except ValidationError as exc:
        lines = [_format_error(e) for e in exc.errors(include_url=False)]
        raise ConfigError(f"{source}: invalid config\n  " + "\n  ".join(lines)) from None


def load_config(path: str | Path) -> tuple[Config, str]:
    """Read and validate a config file.

    Returns
    -------
    config : Config
        The validated configuration; ``config.name`` is filled from the file stem if unset.
    text : str
        The file's text, attached verbatim to MCAP artifacts.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read config file: {exc}") from None
    config = validate_config(parse_yaml(text, str(path)), str(path))
    if config.name is None:
        config = config.model_copy(update={"name": path.stem})
    return config, text


__all__ = [
    "Config",
    "EvaluateConfig",
    "IdentifyConfig",
    "SimulateConfig",
    "TuneConfig",
    "STAGES",
    "config_model",
    "load_config",
    "parse_yaml",
    "validate_config",
]
