"""``ingest:`` section: measured recordings in place of the simulator (docs/contract.md §4, docs/recordings.md).

A config with an ``ingest`` section starts its pipeline with the ``ingest`` stage instead of
``simulate``: the recording named by ``ingest.estimation`` (and ``ingest.validation``, a second
recording or a split of the first) is read, checked, put on a uniform grid and written as
``ingest/signals.mcap`` with one field per configured channel.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal, Optional, Union

from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from flexid.settings.base import Section

#: a ROS 2 message field name (rosidl): the channel names are the fields of ``/signals`` (docs/artifacts.md)
_FIELD_NAME = re.compile(r"(?!.*__)[a-z][a-z0-9_]*(?<!_)")

#: largest recording file read (bytes) unless ``ingest.max_file_bytes`` says otherwise
DEFAULT_MAX_FILE_BYTES = 2_000_000_000


class Channel(Section):
    """Where one signal is in the file, its unit and the scale to SI (value = scale · raw).

    Exactly one locator: ``column`` (delimited text: 0-based index or header name), ``variable``
    (.mat: a variable, optionally ``name[k]`` for column k of a matrix, or ``struct.field``), or
    ``topic`` + ``field`` (MCAP: a field path such as ``effort[0]`` or ``pose.position.x``).
    """

    column: Optional[Union[int, str]] = Field(None, description="delimited text: column index (0-based) or header name")
    variable: Optional[str] = Field(None, description=".mat: variable name; `v[k]` for column k of a matrix, `s.f` for a struct field")
    topic: Optional[str] = Field(None, description="MCAP: topic of the messages, e.g. /joint_states")
    field: Optional[str] = Field(None, description="MCAP: field path in the message, e.g. effort[0]")
    unit: str = Field("", max_length=40, description="unit of the scaled signal (for summary, plots and the model)")
    scale: float = Field(1.0, description="value = scale · recorded value (e.g. counts → rad); must not be 0")

    @field_validator("unit")
    @classmethod
    def _printable_unit(cls, unit: str) -> str:
        """One line of printable text: the unit goes into the MCAP schemas' text (a ``# title [unit]`` comment)."""
        if not unit.isprintable():
            raise ValueError(f"a unit is one line of printable text (no newline, tab or control character), got {unit!r}")
        if "$" in unit:  # the figures label axes with it: matplotlib reads $...$ pairs as mathtext
            from matplotlib.cbook import is_math_text
            from matplotlib.mathtext import MathTextParser

            if is_math_text(unit):
                try:
                    MathTextParser("path").parse(unit)
                except ValueError:
                    raise ValueError(f"a unit with $...$ pairs must be valid matplotlib mathtext (the figures' labels "
                                     f"read them as math; write a literal dollar as \\$), got {unit!r}") from None
        return unit

    @model_validator(mode="after")
    def _one_locator(self) -> "Channel":
        given = [k for k in ("column", "variable", "topic") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of column (text), variable (.mat), or topic + field (MCAP); "
                             f"got {', '.join(given) or 'none'}")
        if (self.topic is None) != (self.field is None):
            raise ValueError("topic and field go together (MCAP: topic: /joint_states, field: \"effort[0]\")")
        if isinstance(self.column, int) and self.column < 0:
            raise ValueError(f"column must be ≥ 0 (0-based), got {self.column}")
        if self.scale == 0:
            raise ValueError("scale must not be 0")
        return self


class Recording(Section):
    """One recording file and how to read it."""

    path: str = Field(..., min_length=1, description="file, relative to the config file: .csv .tsv .txt .dat | .mat | .mcap")
    format: Literal["auto", "text", "mat", "mcap"] = Field("auto", description="auto: from the file name's suffix")
    sample_time: Optional[float] = Field(None, ge=1e-6, le=1e6, description="s; required when the file has no time "
                                         "column; with resample: linear, the grid's step. At least 1 µs: the MCAP log "
                                         "times are whole nanoseconds, so a shorter step would be rounded by more than "
                                         "0.05 %; at most 10⁶ s (11.6 days): the record's times stay within 1e10 s")
    time: Optional[Union[int, str]] = Field(None, description="column / variable / MCAP field path of the times in s "
                                            "(MCAP default: the log time)")
    time_scale: float = Field(1.0, gt=0, description="seconds per unit of the time column (e.g. 0.001 for ms)")
    timestamps: Literal["log_time", "publish_time", "header"] = Field(
        "log_time", description="MCAP without `time`: log time, publish time, or each message's header.stamp")
    channels: dict[str, Channel] = Field(..., min_length=1, max_length=64, description="name -> where it is in the file")
    delimiter: Literal["auto", "comma", "tab", "whitespace", "semicolon"] = Field(
        "auto", description="delimited text: auto detects it from the first data line")
    header: Literal["auto", "yes", "no"] = Field("auto", description="delimited text: auto: a header if the first "
                                                 "non-comment line is not all numbers (or gaps: empty, nan, NA, N/A, null cells)")
    comment: str = Field("#", min_length=1, max_length=1, description="delimited text: lines starting with it are skipped")
    start: Optional[float] = Field(None, description="s: drop samples before this time (record time)")
    stop: Optional[float] = Field(None, description="s: drop samples after this time (record time)")
    resample: Literal["none", "linear"] = Field("none", description="none: the times must be a uniform grid; "
                                                "linear: interpolate onto a uniform grid at sample_time")
    gaps: Literal["error", "interpolate"] = Field("error", description="NaN/inf in a channel: error (naming where) "
                                                 "or linear interpolation across it (at the record's start or end: the nearest finite value)")
    max_gap_ratio: float = Field(1.5, gt=1, le=1000, description="uniform-grid check: the largest step may be at most "
                                 "this times the median step (larger: an error naming it)")
    jitter_tolerance: float = Field(0.01, gt=0, lt=0.5, description="uniform-grid check: the std of the times about "
                                    "their least-squares grid at most this fraction of the sample time; more needs "
                                    "resample: linear")

    @field_validator("channels")
    @classmethod
    def _names(cls, v: dict) -> dict:
        bad = [n for n in v if not _FIELD_NAME.fullmatch(n) or n in ("t", "sample_time", "first_index")]
        if bad:
            raise ValueError(f"channel names must be lowercase identifiers (letters a-z, digits, single underscores; "
                             f"a letter first, no underscore last: the field names of signals.mcap's ROS 2 messages) "
                             f"other than 't', 'sample_time' and 'first_index', got {bad}")
        return v

    @model_validator(mode="after")
    def _one_channel_per_place(self) -> "Recording":
        """Two channels read from one place are one series: identify's regression of it on itself is singular."""
        places: dict = {}
        for name, ch in self.channels.items():
            places.setdefault((ch.column, ch.variable, ch.topic, ch.field), []).append(name)
        same = [names for names in places.values() if len(names) > 1]
        if same:
            raise ValueError(f"channels {' and '.join(same[0])} read the same "
                             + ("column" if self.channels[same[0][0]].column is not None else "variable or field")
                             + " of the file: one recorded series (an input and an output of it fit each other "
                               "exactly); give each channel its own place")
        return self

    @model_validator(mode="after")
    def _times(self) -> "Recording":
        if self.resample == "linear" and self.sample_time is None:
            raise ValueError("resample: linear needs sample_time (the step of the uniform grid, s)")
        if self.start is not None and self.stop is not None and self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be after start ({self.start})")
        delimiter = {"comma": ",", "tab": "\t", "semicolon": ";"}.get(self.delimiter)
        if self.comment.isalnum() or self.comment in "+-. \t" or self.comment == delimiter:
            # a line is cut at its comment character: in a number ('-5.9e-03' at 'e'), a name, or at the delimiter
            raise ValueError(f"comment: {self.comment!r} can be part of a data line (a letter or digit, as in 1e-3, nan "
                             f"or a column name; '+', '-', '.', a space, a tab) or is the delimiter; use another "
                             f"character, e.g. '#' or '%'")
        return self


class Split(Section):
    """The validation record is the tail of the estimation recording."""

    split: float = Field(..., gt=0, lt=1, description="fraction of the recording that is estimation data; the rest validates")


def _validation_kind(v) -> str:
    if isinstance(v, dict):
        return "split" if "split" in v else "recording"
    return "split" if isinstance(v, Split) else "recording"


class IngestConfig(Section):
    estimation: Recording = Field(..., description="the recording the model is estimated on")
    validation: Optional[Annotated[Union[Annotated[Split, Tag("split")], Annotated[Recording, Tag("recording")]],
                                   Discriminator(_validation_kind)]] = Field(
        None, description="{split: f} or a second recording with the same keys as estimation (written to validation.mcap)")
    detrend: Literal["none", "mean", "linear"] = Field("none", description="subtract each channel's mean or "
                                                       "least-squares line (estimated per record)")
    max_file_bytes: int = Field(DEFAULT_MAX_FILE_BYTES, ge=1, le=50_000_000_000,
                                description="largest recording file read, bytes")

    @model_validator(mode="after")
    def _same_channels(self) -> "IngestConfig":
        v = self.validation
        if isinstance(v, Recording) and set(v.channels) != set(self.estimation.channels):
            raise ValueError(f"validation.channels must name the same channels as estimation.channels "
                             f"({sorted(self.estimation.channels)}), got {sorted(v.channels)}")
        if isinstance(v, Recording):  # validation.mcap, the model and the fit take estimation's units
            other = [f"{n} ({v.channels[n].unit!r}, estimation {c.unit!r})" for n, c in self.estimation.channels.items()
                     if v.channels[n].unit != c.unit]
            if other:
                raise ValueError(f"validation.channels must give each channel estimation's unit (a scale converts the "
                                 f"recorded values to it), got another for {', '.join(other)}")
        return self
