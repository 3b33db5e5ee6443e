"""The run configuration: one YAML file, validated by pydantic v2, unknown keys rejected.

Each stage's section lives in its own module (``flexid.settings.simulate`` ...); this
module holds the root model and the loader that turns pydantic's errors into messages
naming the file, the dotted key path, the bad value and what is allowed.
"""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Optional

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    model_validator,
)
from yaml.constructor import ConstructorError

from flexid.control.cost import COSTS
from flexid.errors import ConfigError, error_location, requirement
from flexid.optim import OPTIMIZERS
from flexid.plant.excitation import EXCITATIONS
from flexid.settings.adapt import AdaptConfig
from flexid.settings.base import Section
from flexid.settings.evaluate import EvaluateConfig
from flexid.settings.export import ExportConfig
from flexid.settings.identify import SIMULATED_INPUTS, SIMULATED_OUTPUTS, IdentifyConfig
from flexid.settings.ingest import IngestConfig, Recording, Split
from flexid.settings.simulate import SimulateConfig, simulate_model
from flexid.settings.tune import TuneConfig, tune_model
from flexid.store.catalog import SOURCES

#: a run name (and a config file stem used as one): no leading dot, so "." and ".." cannot leave the
#: runs folder; "," "=" "+" for sweep point ids (seed=3,simulate.payload_mass=0.02)
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.,=+-]*$"
NAME_MAX_LENGTH = 100


class Config(Section):
    """The whole run: a name, one seed, and a section per stage.

    Built at import, with the schema of every section in it (the sections themselves are built on
    their first direct use: :class:`~flexid.schema.Section`); an absent section's default is ``{}``
    validated by this model's own schema (``validate_default``), the same value as ``SimulateConfig()``
    without building SimulateConfig's validator as well (docs/performance.md).
    """

    model_config = ConfigDict(defer_build=False)

    name: str | None = Field(
        None,
        pattern=NAME_PATTERN,
        max_length=NAME_MAX_LENGTH,
        description="run folder name under --runs-dir; defaults to the config file's stem",
    )
    seed: int = Field(1, ge=0, le=2**32 - 1, description="one seed drives every random choice of the run")
    simulate: SimulateConfig = Field(default_factory=dict)
    identify: IdentifyConfig = Field(default_factory=dict)
    tune: TuneConfig = Field(default_factory=dict)
    evaluate: EvaluateConfig = Field(default_factory=dict)
    adapt: typing.Optional[AdaptConfig] = Field(None, description="optional: the payload pickup and the self-tuning loop (flexid adapt)")
    ingest: Optional[IngestConfig] = Field(None, description="measured recordings: the pipeline starts with "
                                           "`ingest` instead of `simulate` (docs/recordings.md)")
    export: Optional[ExportConfig] = Field(None, description="optional: the exported controller's actuator limits "
                                           "(flexid export)")

    @model_validator(mode="before")
    @classmethod
    def _recording_defaults(cls, data: Any) -> Any:
        # a recording has no FD beam: evaluate.plants defaults to the model alone there
        if isinstance(data, dict) and data.get("ingest") is not None:
            ev = data.get("evaluate")
            if ev is None or (isinstance(ev, dict) and "plants" not in ev):
                data = {**data, "evaluate": {**(ev or {}), "plants": ["model"]}}
        return data

    @model_validator(mode="after")
    def _signal_sources(self) -> "Config":
        idn = self.identify
        if self.ingest is not None:
            names = list(self.ingest.estimation.channels)
            for key, name in (("input", idn.input), ("output", idn.output)):
                if name not in names:
                    raise ValueError(f"identify.{key}: {name!r} is not a channel of ingest.estimation.channels "
                                     f"(they are: {', '.join(names)})")
            fd = [k for k, plants in (("tune.plants", self.tune.plants), ("evaluate.plants", self.evaluate.plants))
                  if "fd" in plants]
            if fd or self.evaluate.variants.damping_ratio or self.evaluate.variants.payload_mass:
                raise ValueError(f"{(fd or ['evaluate.variants'])[0]}: the FD beam variants need simulate; a recording "
                                 f"(ingest) has no FD beam: use the model (and tune's model samples) instead")
            if idn.validation == "experiment" and self.ingest.validation is None:
                raise ValueError("identify.validation: 'experiment' needs ingest.validation (a split or a second recording)")
            if self.adapt is not None:  # it sent the user to flexid simulate, which a recording config refuses
                raise ValueError("adapt: the payload pickup is simulated on the FD beam, and a recording (ingest) has "
                                 "none: remove the adapt section (or the ingest section to simulate the beam)")
            return self
        for key, name, allowed in (("input", idn.input, SIMULATED_INPUTS), ("output", idn.output, SIMULATED_OUTPUTS)):
            if name not in allowed:
                raise ValueError(f"identify.{key}: {name!r} is not a simulated signal (allowed: {', '.join(allowed)}; "
                                 f"channel names need an ingest section)")
        if idn.validation == "experiment" and self.simulate.validation is None:
            raise ValueError("identify.validation: 'experiment' needs a validation experiment, but simulate.validation "
                             "is not set (add simulate.validation {torque, duration}, or use identify.validation: split)")
        if self.adapt is not None and self.tune.controller != "pid2dof":  # else flexid run failed at its last stage
            raise ValueError(f"adapt: the adaptive loop re-designs a 2-DOF PID, and tune.controller is "
                             f"{self.tune.controller!r}: set tune.controller: pid2dof (or remove the adapt section)")
        return self

    @model_validator(mode="after")
    def _tuning_budget(self) -> "Config":
        ident = self.identify
        order = max(ident.orders) if self.tune.model_order == "best" else int(self.tune.model_order)
        ts, source = self.simulate.time_step, "simulate.time_step × identify.decimate"
        if self.ingest is not None:  # simulate is ignored: the recording's sample time, if the config gives it
            ts, source = self.ingest.estimation.sample_time, "ingest.estimation.sample_time × identify.decimate"
            if ts is None:  # a time column's step is known once read: the tune stage checks on the model's Ts
                return self
        problems = self.tune.budget_problems(
            sample_time=ts * ident.decimate, fd_states=self.simulate.fd_states,
            model_states=2 * order + ident.integrators + ident.delay, ts_source=source)
        if problems:
            raise ValueError("\n".join(f"tune.{key}: {msg}" for key, msg in problems))
        return self

    def warnings(self, stage: str) -> list[str]:
        """Valid settings of ``stage`` that are probably not what was meant, each naming its key.

        :func:`flexid.stages.run_stage` prints them as ``warning: ...`` lines on stderr when the stage runs.
        """
        if stage == "simulate":
            return self.simulate.warnings()
        if stage == "ingest":
            out = []
            if "simulate" in self.model_fields_set:
                out.append("simulate: ignored: this config has an ingest section, so its signals are the recordings "
                           "(remove the simulate section, or the ingest section to simulate the beam)")
            if self.ingest is not None and self.ingest.validation is not None and self.identify.validation == "split":
                out.append("ingest.validation: not used by identify: identify.validation is split, so identify "
                           f"splits signals.mcap itself ({self.identify.split:g} of it to estimate); set "
                           "identify.validation: experiment to validate on ingest's validation.mcap")
            return out
        section = getattr(self, stage, None)
        out = self.tune.shaper.warnings("tune.shaper") if stage == "tune" and self.tune.shaper is not None else []
        if stage == "identify" and self.identify.validation == "experiment":
            out += [f"identify.{key}: ignored: identify.validation is experiment (it applies to a split)"
                    for key in ("split", "initial_state") if key in self.identify.model_fields_set]
        if stage == "tune":
            out += [f"tune.{name}: ignored: {name} is not in tune.optimizers ({', '.join(self.tune.optimizers)})"
                    for name in OPTIMIZERS.names() if name in self.tune.model_fields_set and name not in self.tune.optimizers]
        variants, plants = getattr(section, "variants", None), getattr(section, "plants", None)
        if variants is not None and plants is not None and "fd" not in plants and (variants.damping_ratio or variants.payload_mass):
            out.append(f"{stage}.variants: ignored: {stage}.plants is {list(plants)}, and the variants are FD beams "
                       f"(add fd to {stage}.plants to use them)")
        return out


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
            simulate=(sim, Field(default_factory=dict)), tune=(tune, Field(default_factory=dict)),
        )
        _MODEL["key"] = key
    return _MODEL["model"]  # type: ignore[return-value]


#: deepest nesting of mappings/lists a config may have (the real configs use 3); the YAML composer
#: recurses per level, so without a bound a few hundred levels end in a RecursionError
MAX_DEPTH = 50
#: most values (scalars, lists, mappings) a config may hold once its aliases are expanded: nested
#: aliases grow exponentially (a 1.4 KB "billion laughs" is 10^9 values) and pydantic walks them all
MAX_VALUES = 1_000_000


class _LimitError(yaml.YAMLError):
    """A config that is valid YAML but too deep, too large, or ambiguous (a duplicate key, a YAML 1.1 reading)."""


class _Loader(yaml.SafeLoader):
    """The config dialect: YAML 1.2's core schema (docs/contract.md §2), bounded, with duplicate keys rejected.

    PyYAML's ``SafeLoader`` with the resolvers of the YAML 1.2 core schema in place of its
    YAML 1.1 ones: ``true``/``false`` are the only booleans, an
    integer is decimal (``020`` is 20), ``0o17`` or ``0x1F``; ``71e9`` and ``1e6`` are floats.
    Plain scalars that YAML 1.1 reads otherwise (``020`` octal 16, ``1:30`` base-60 90, ``yes``,
    ``no``, ``on``, ``off`` booleans, ``1_000``, ``0b101``) are refused by :func:`_check_dialect`
    with the file, line and key, so that no file means one thing here and another in a YAML 1.1
    tool. ``<<`` merge keys are kept.
    """

    yaml_implicit_resolvers: dict = {}  # none of SafeLoader's YAML 1.1 ones: the 1.2 core schema's are added below

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise _LimitError(f"line {mark.line + 1}: nested more than {MAX_DEPTH} levels deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        self._plain: set[int] = set()
        node = super().compose_document()
        _check_expanded_size(node)
        _check_dialect(node, self._plain)
        return node

    def compose_scalar_node(self, anchor):
        event = self.peek_event()
        node = super().compose_scalar_node(anchor)
        if event.tag in (None, "!") and event.implicit[0]:  # plain and untagged: the resolvers chose its type
            self._plain.add(id(node))
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                if not isinstance(key, str):
                    what = "null" if key is None else _YAML_TYPES.get(type(key), "not text")
                    shown = key_node.value if isinstance(key_node, yaml.ScalarNode) else _short(key)
                    raise _LimitError(f"line {line}: the key {shown} is {what}, not a name; "
                                      f"config keys are words such as `sections` (quote it to mean the text)")
                first = seen.setdefault(key, line)
                if first != line:
                    raise _LimitError(f"duplicate key {_short(key)} on lines {first} and {line} (a key may appear once per mapping)")
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        """A YAML 1.2 core integer: decimal, ``0o`` octal or ``0x`` hexadecimal, optionally signed."""
        text = self.construct_scalar(node)
        match = _INT.fullmatch(text)
        if match is None:
            raise ConstructorError(None, None, f"{text!r} is not a YAML 1.2 integer", node.start_mark)
        return int(text, 8 if text.startswith("0o") else 16 if text.startswith("0x") else 10)  # int() takes 0o/0x in base


#: what a YAML value that is not text is, in a message
_YAML_TYPES = {int: "a number", float: "a number", bool: "a boolean", list: "a list", dict: "a mapping"}

_NULL = re.compile(r"~|null|Null|NULL|")
_BOOL = re.compile(r"true|True|TRUE|false|False|FALSE")
_INT = re.compile(r"[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+")
_FLOAT = re.compile(r"[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN)")
for _tag, _pattern, _first in (
    ("null", _NULL, ["~", "n", "N", ""]),
    ("bool", _BOOL, list("tTfF")),
    ("int", _INT, list("-+0123456789")),
    ("float", _FLOAT, list("-+.0123456789")),
    ("merge", re.compile(r"<<"), ["<"]),
):
    _Loader.add_implicit_resolver(f"tag:yaml.org,2002:{_tag}", re.compile(f"^(?:{_pattern.pattern})$"), _first)
_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)

#: plain scalars YAML 1.1 reads otherwise than YAML 1.2 (a pattern, what 1.1 makes of it, what to write)
_YAML_1_1 = (
    (re.compile(r"y|Y|yes|Yes|YES|n|N|no|No|NO|on|On|ON|off|Off|OFF"), "a boolean in YAML 1.1 and text in YAML 1.2",
     "write true or false, or quote it for text"),
    (re.compile(r"[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?"), "a base-60 number in YAML 1.1 ({sexagesimal}) and "
     "text in YAML 1.2", "write the number in one unit (e.g. seconds), or quote it for text"),
    (re.compile(r"[-+]?0b[01_]+"), "a binary integer in YAML 1.1 and text in YAML 1.2", "write it in decimal"),
    (re.compile(r"[-+]?0[0-9_]+"), "a number with a leading zero: octal in YAML 1.1{octal}, decimal in YAML 1.2",
     "write it without the leading zero, or with 0o (0o17) if you mean octal"),
    (re.compile(r"[-+]?(?:0x)?[0-9a-fA-F_.]*_[0-9a-fA-F_.]*(?:[eE][-+]?[0-9]+)?"), "a number in YAML 1.1 and text in YAML 1.2",
     "write it without underscores"),
)


def _sexagesimal(text: str) -> str:
    sign = -1 if text.startswith("-") else 1
    value = 0.0
    for part in text.lstrip("+-").replace("_", "").split(":"):
        value = value * 60 + float(part)
    return f"{sign * value:g}"


def _octal(text: str) -> str:
    digits = text.lstrip("+-").replace("_", "")
    if not digits or any(c not in "01234567" for c in digits):
        return ""
    return f" ({'-' if text.startswith('-') else ''}{int(digits, 8)})"


def _number_text(text: str) -> bool:
    """Whether ``text`` without its underscores is a YAML 1.2 number."""
    bare = text.replace("_", "")
    return bool(_INT.fullmatch(bare) or _FLOAT.fullmatch(bare))


def _check_dialect(root, plain: set[int]) -> None:
    """Raise :class:`_LimitError` at the first plain scalar that YAML 1.1 would read otherwise (line and key).

    ``plain`` holds the ids of the untagged plain scalars (an explicit ``!!str yes`` is the user's choice).
    """
    seen: set[int] = set()

    def walk(node, where: str) -> None:
        if id(node) in seen:  # an alias: checked where its anchor is
            return
        seen.add(id(node))
        if isinstance(node, yaml.ScalarNode):
            if id(node) in plain:
                for pattern, reading, advice in _YAML_1_1:
                    if pattern.fullmatch(node.value) and (reading != _YAML_1_1[-1][1] or _number_text(node.value)):
                        if "{sexagesimal}" in reading:
                            reading = reading.format(sexagesimal=_sexagesimal(node.value))
                        elif "{octal}" in reading:
                            reading = reading.format(octal=_octal(node.value))
                        raise _LimitError(f"line {node.start_mark.line + 1}: {where or 'the top level'}: {node.value} "
                                          f"is {reading}; flexid reads YAML 1.2 and refuses it: {advice}")
        elif isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                walk(child, f"{where}[{i}]")
        elif isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else "?"
                path = f"{where}.{name}" if where else name
                walk(key, path)
                walk(value, path)

    walk(root, "")


def _check_expanded_size(root) -> None:
    """Raise :class:`_LimitError` if the document expands to more than :data:`MAX_VALUES` values.

    An alias is a reference to an anchored node, so the composed graph stays small; the size
    after expansion is computed on the graph with one memoised count per node (depth ≤ MAX_DEPTH).
    """
    sizes: dict[int, int] = {}

    def size(node) -> int:
        key = id(node)
        if key in sizes:
            if sizes[key] < 0:
                mark = node.start_mark
                raise _LimitError(f"line {mark.line + 1}: an alias refers to the structure that contains it "
                                  f"(recursive structures are not allowed)")
            return sizes[key]
        sizes[key] = -1  # in progress: meeting it again below means a cycle
        children = node.value if isinstance(node, yaml.SequenceNode) else []
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]  # each key, then its value
        total = 1
        for child in children:
            total += size(child)
            if total > MAX_VALUES:
                break
        sizes[key] = total
        return total

    total = size(root)
    if total > MAX_VALUES:
        raise _LimitError(
            f"more than {MAX_VALUES} values, counting each alias (*name) as the structure it stands for; "
            f"nested aliases grow exponentially, and no config needs that many"
        )


def parse_yaml(text: str, source: str = "<config>") -> Any:
    """Parse YAML text with the project's number rules and limits; errors name ``source``."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader constructs as SafeLoader does
    except _LimitError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        # PyYAML names a parsed string "<unicode string>": name the file instead
        message = str(exc).replace('"<unicode string>"', f'"{source}"')
        raise ConfigError(f"{source}: not valid YAML: {_short(message, 400)}") from None
    except RecursionError:  # a recursive alias (&a [*a]) reached the constructor
        raise ConfigError(f"{source}: an alias refers to itself (recursive YAML structures are not allowed)") from None


#: longest rendering of a value in a message, and most problems listed
MAX_SHOWN = 80
MAX_ERROR_LINES = 20
MAX_LINE = 400


def _short(value: Any, most: int = MAX_SHOWN) -> str:
    """``repr`` of ``value`` (``str`` kept as is), cut to ``most`` characters with the total size."""
    text = value if isinstance(value, str) and most > MAX_SHOWN else repr(value)
    if len(text) <= most:
        return text
    if isinstance(value, (list, tuple, dict)):
        size = f"{len(value)} items"
    elif isinstance(value, str):
        size = f"{len(value)} characters"
    else:
        size = f"{len(text)} characters"
    return f"{text[:most]}… ({size})"


#: loc parts pydantic adds for union members and wrapper validators: not keys the user wrote
_TAG_PREFIXES = ("function-", "tagged-union", "literal[", "lax-or-strict", "json-or-python", "chain[", "nullable[",
                 "is-instance[", "constrained-", "list[", "tuple[", "dict[", "union[")
_TAG_NAMES = {"int", "float", "str", "bool", "none", "list", "tuple", "dict", "set", "bytes"}


def annotation_models(annotation: Any) -> list[type[BaseModel]] | None:
    """The pydantic models a field's annotation can hold (unions, Optional, Annotated), or
    ``None`` if it holds a mapping with free keys; ``[]`` for a leaf (number, list, literal...)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return annotation_models(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        members = [annotation_models(arg) for arg in typing.get_args(annotation)]
        return None if None in members else [m for models in members for m in models]
    if origin in (dict, typing.Mapping) or annotation is dict:
        return None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return []


def allowed_keys(loc: tuple) -> list[str] | None:
    """The keys the config mapping at ``loc`` accepts, sorted; ``None`` if they cannot be told.

    Parameters
    ----------
    loc : tuple
        A pydantic error location up to the mapping (``("simulate", "torque", "bang_bang")``):
        a union member's tag (an excitation's ``kind``) picks that member; a list index, a free
        mapping or a leaf gives ``None``.
    """
    models: list[type[BaseModel]] = [config_model()]
    for part in loc:
        if isinstance(part, int):
            return None
        fields = {name: f for m in models for name, f in m.model_fields.items()}
        if part in fields:
            models = annotation_models(fields[part].annotation) or []
            if not models:
                return None
            continue
        branch = [m for m in models if "kind" in m.model_fields and m.model_fields["kind"].default == part]
        if branch:
            models = branch
        elif not _is_tag(part):
            return None
    return sorted({name for m in models for name in m.model_fields})


def _unknown_key(where: str, loc: tuple, raw_loc: tuple | None = None) -> str:
    allowed = allowed_keys(tuple(loc[:-1]))
    # a key directly under ingest.validation: the keys of the branch written (split or a recording); a key nested
    # deeper (a channel's) is checked against the keys of where it is, as allowed_keys finds them
    if raw_loc is not None and raw_loc != loc and len(raw_loc) == 4:
        branch = Split if raw_loc[2] == "split" else Recording
        allowed = sorted(branch.model_fields)
        if loc[-1] in Recording.model_fields and branch is Split:
            return (f"{where}: unknown key beside split (ingest.validation is either {{split: f}} or a second "
                    f"recording with path, channels, ...: not both)")
    if not allowed:
        return f"{where}: unknown key (check the spelling; see configs/paper.yaml for every key)"
    close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return f"{where}: unknown key ({hint}allowed: {', '.join(allowed)})"


def _is_tag(part: Any) -> bool:
    return isinstance(part, str) and (part in _TAG_NAMES or part.startswith(_TAG_PREFIXES) or "[" in part)


def _hint(value: Any, kinds: set[str]) -> str:
    if isinstance(value, bool) and kinds & {"int_type", "float_type"}:
        return " (true/false is not a number)"
    if isinstance(value, str) and kinds & {"int_type", "float_type", "bool_type"}:
        try:
            x = float(value)
        except ValueError:
            pass
        else:  # YAML reads inf, -inf and nan unquoted as strings too
            return (" (a quoted number is a string: remove the quotes)" if math.isfinite(x) else
                    " (YAML writes infinity .inf or -.inf and not-a-number .nan)")
    if isinstance(value, float) and "int_type" in kinds and value.is_integer():
        return " (write it without a decimal point)"
    return ""


#: a line of a section's check that names a key below the section: ``torque.clock: clock = ...``
_KEYED = re.compile(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*): (.+)", re.S)


def _keyed_line(where: str, loc: tuple, line: str) -> str | None:
    """``line`` as ``<where>.<key>: message`` if it starts with a key of the section at ``loc``, else None."""
    match = _KEYED.fullmatch(line)
    if match is None:
        return None
    allowed = allowed_keys(tuple(p for p in loc if not _is_tag(p))) or []
    if match.group(1).split(".")[0] not in allowed:
        return None
    key = match.group(1) if where == "<root>" else f"{where}.{match.group(1)}"
    return f"{key}: {match.group(2)}"


def _format_group(where: str, errs: list[dict]) -> str | list[str]:
    """One message for the errors pydantic reports at one user key (several for a union), or one
    per key a section's check names."""
    value = errs[0].get("input")
    kind = errs[0]["type"]
    if kind == "extra_forbidden":
        return _unknown_key(where, errs[0]["loc"], errs[0].get("raw_loc"))
    if kind == "missing":
        return f"{where}: required key is missing"
    kinds = {e["type"] for e in errs}
    if len(errs) > 1:  # a union: say every accepted form once, in pydantic's order
        msg = "must be " + " or ".join(dict.fromkeys(requirement(e) for e in errs))
    elif errs[0]["msg"].startswith("Value error, "):
        msg = errs[0]["msg"][len("Value error, "):]
        keyed = [_keyed_line(where, errs[0]["loc"], line) for line in msg.split("\n")]
        if all(keyed):  # a check on a section that names its keys (one per line)
            return keyed  # type: ignore[return-value]
    else:
        msg = "must be " + requirement(errs[0])
    if kind in ("too_long", "too_short") and isinstance(value, (list, tuple)):
        return f"{where}: {msg}, got {len(value)} items"
    if isinstance(value, dict) or " got " in msg or msg.endswith(" got") or (isinstance(value, str) and repr(value) in msg):
        # a cross-field check names the keys itself; a custom check may already show the value
        return f"{where}: {msg}"
    return f"{where}: {msg}, got {_short(value)}{_hint(value, kinds)}"


def _without_validation_tag(loc: tuple) -> tuple:
    """``loc`` without the branch tag of ``ingest.validation`` (``split`` / ``recording``): the user wrote
    ``ingest.validation.split``, not ``ingest.validation.split.split``."""
    if len(loc) > 3 and loc[:2] == ("ingest", "validation") and loc[2] in ("split", "recording"):
        return loc[:2] + loc[3:]
    return loc


def format_errors(errors: list[dict]) -> list[str]:
    """pydantic errors as one line per offending key, in order, union branches merged."""
    groups: dict[str, list[dict]] = {}
    for err in errors:
        err = {**err, "loc": _without_validation_tag(tuple(err["loc"])), "raw_loc": tuple(err["loc"])}
        loc = tuple(p for p in err["loc"] if not _is_tag(p))
        # the excitation union's branch tag (simulate.torque.<kind>.field): keep only the user's keys
        loc = tuple(p for i, p in enumerate(loc) if not (i and loc[i - 1] == "torque" and p in EXCITATIONS))
        groups.setdefault(error_location(loc), []).append(err)
    lines = []
    for where, errs in groups.items():
        message = _format_group(where, errs)
        lines.extend([message] if isinstance(message, str) else message)
    # a custom check may quote a long value itself: keep every line readable
    return [line if len(line) <= MAX_LINE else line[:MAX_LINE] + f"… ({len(line)} characters)" for line in lines]


def validate_config(data: Any, source: str = "<config>") -> Config:
    """Validate a parsed mapping; raise :class:`ConfigError` listing every problem."""
    if data is None:
        raise ConfigError(
            f"{source}: the file has no keys (it is empty or only comments); write the keys you want, "
            f"e.g. `name: myrun` (configs/paper.yaml lists every key)"
        )
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of keys, got {type(data).__name__}")
    try:
        return config_model().model_validate(data)
    except ValidationError as exc:
        lines = format_errors(exc.errors(include_url=False))
        if len(lines) > MAX_ERROR_LINES:
            lines = lines[:MAX_ERROR_LINES] + [f"… and {len(lines) - MAX_ERROR_LINES} more"]
        raise ConfigError(f"{source}: invalid config\n  " + "\n  ".join(lines)) from None


def read_text_file(path: Path, kind: str) -> str:
    """The UTF-8 text of ``path``; :class:`ConfigError` naming the file and ``kind`` ("config file") if it cannot be read."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {kind} not found") from None
    except IsADirectoryError:
        run = any((path / stage).is_dir() for stage in SOURCES)  # a run folder, given for its config
        hint = f" (a run folder: flexid runs --runs-dir {path.parent} lists it; give its config file)" if run else ""
        raise ConfigError(f"{path}: is a folder, not a {kind}{hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {kind}: {exc}") from None


def load_config(path: str | Path) -> tuple[Config, str]:
    """Read and validate a config file.

    Returns
    -------
    config : Config
        The validated configuration; ``config.name`` is filled from the file stem if unset
        (the stem must then pass the same check as ``name:``).
    text : str
        The file's text, attached verbatim to MCAP artifacts.
    """
    path = Path(path)
    text = read_text_file(path, "config file")
    config = validate_config(parse_yaml(text, str(path)), str(path))
    if config.name is None:
        stem = path.stem
        if not re.fullmatch(NAME_PATTERN, stem) or len(stem) > NAME_MAX_LENGTH:
            raise ConfigError(
                f"{path}: the file name's stem {_short(stem)} is not a valid run name (letters, digits, "
                f"'_', '.', '-', ',', '=', '+', not starting with a dot, at most {NAME_MAX_LENGTH} characters); "
                f"rename the file or set `name:` in it"
            )
        config = config.model_copy(update={"name": stem})
    return config, text


__all__ = [
    "Config",
    "EvaluateConfig",
    "IdentifyConfig",
    "SimulateConfig",
    "TuneConfig",
    "IngestConfig",
    "config_model",
    "NAME_PATTERN",
    "NAME_MAX_LENGTH",
    "load_config",
    "read_text_file",
    "parse_yaml",
    "validate_config",
    "format_errors",
]
