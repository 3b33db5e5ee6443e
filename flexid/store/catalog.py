"""The stage catalog: every stage's name, files, upstream stages, seed use and figure module, once.

The CLI, ``flexid run`` (:func:`pipeline`), the settings, the store (paths, staleness, recovery)
and the sweep read it. Adding a stage is one :func:`register_stage` call (a built-in stage: one
entry in the list below) plus its module ``flexid.stages.<name>`` with ``run(ctx)``; the CLI makes
``flexid <name> CONFIG`` of every stage with a ``summary`` registered before it builds its app.
This module imports nothing of flexid (the CLI reads it before ``--help``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable


@dataclass(frozen=True)
class Stage:
    """One stage: the command ``flexid <name> CONFIG``, the folder ``<run>/<name>/`` and the config section."""

    name: str
    #: artifact key -> file name in the stage folder (docs/contract.md §3)
    files: dict[str, str]
    #: the stages whose artifacts it reads (the pipeline's DAG), each registered before it
    upstream: tuple[str, ...] = ()
    #: whether it draws random numbers (the run's ``seed`` is then one of its parameters)
    seeded: bool = False
    #: its figure module under ``flexid.plots`` (None: it draws none)
    plots: str | None = None
    #: whether ``flexid run`` runs it (``export`` is made on request only)
    pipeline: bool = True
    #: ``when(config) -> bool``: whether ``flexid run`` runs it for that config (None: always)
    when: Callable[[Any], bool] | None = field(default=None, compare=False)
    #: the help text of its command (the CLI makes a command of every stage that has one)
    summary: str = ""


#: name -> stage, in pipeline order (registration order)
STAGES: dict[str, Stage] = {}


def register_stage(stage: Stage) -> None:
    """Add ``stage`` to the catalog (after its upstream stages); a name already taken is refused."""
    if stage.name in STAGES:
        raise ValueError(f"stage {stage.name!r} is already registered")
    unknown = [up for up in stage.upstream if up not in STAGES]
    if unknown:
        raise ValueError(f"stage {stage.name!r}: upstream {', '.join(unknown)} not registered (register it first)")
    STAGES[stage.name] = stage


#: the stages that make a run's signals; a config with an ``ingest`` section starts with ingest, others
#: with simulate, and an ``upstream`` entry "simulate" stands for the config's one (:func:`upstream_of`)
SOURCES = ("simulate", "ingest")


def _records(config: Any) -> bool:
    return getattr(config, "ingest", None) is not None


def source_of(config: Any = None, root: Any = None) -> str:
    """The stage that made the run's signals: ``ingest`` for a config with an ``ingest`` section, else
    ``simulate``; without a config (``flexid runs``), ingest when only its folder exists under ``root``."""
    if config is not None:
        return "ingest" if _records(config) else "simulate"
    if root is not None and (root / "ingest").is_dir() and not (root / "simulate").is_dir():
        return "ingest"
    return "simulate"


def upstream_of(stage: str, config: Any = None, root: Any = None) -> tuple[str, ...]:
    """The stage's upstream stages, simulate replaced by the config's source stage (:func:`source_of`)."""
    source = source_of(config, root)
    return tuple(source if up == "simulate" else up for up in STAGES[stage].upstream)


#: the files of a source stage (simulate's or ingest's): identify and evaluate read either by these names
_SIGNAL_FILES = {"signals": "signals.mcap", "summary": "summary.json", "validation": "validation.mcap"}

for _stage in (
    Stage("simulate", _SIGNAL_FILES, seeded=True, plots="simulate", when=lambda config: not _records(config), summary=(
              "Simulate the hub-beam-payload by finite differences under the simulate.torque excitation "
              "(bang_bang, prbs, multisine, chirp), and the optional simulate.validation experiment. Writes "
              "signals.mcap (topic /signals), validation.mcap, summary.json (natural frequencies, λ²) and plots.")),
    Stage("ingest", _SIGNAL_FILES, plots="ingest", when=_records, summary=(
              "Read the recordings of ingest.estimation (and ingest.validation) -- delimited text, .mat or MCAP "
              "(JSON or ROS 2 CDR) -- check, trim, grid, scale and detrend them. Writes signals.mcap (/signals: t "
              "and one field per channel), validation.mcap, summary.json (jitter, clipping, gaps, excited band) "
              "and plots.")),
    Stage("identify", {"model": "model.json", "fit": "fit.mcap"}, ("simulate",), plots="identify", summary=(
        "Fit ARX models of every order in identify.orders by recursive least squares on the signals "
        "identify.input and identify.output (simulate's torque and tip, or ingest's channels), validate them, and pick "
        "the best. Writes model.json (with the parameter covariance), fit.mcap, plots.")),
    Stage("tune", {"result": "result.json", "history": "history.mcap"}, ("identify",), seeded=True, plots="tune",
          summary=("Tune a discrete PID (eq. 24, or 2-DOF with tune.controller: pid2dof) by the optimisers in "
                   "tune.optimizers (GA and PSO of the paper, DE) on the identified model and optionally FD beam "
                   "variants or, for a recording, the model's uncertainty (tune.plants: model_samples, model_modes), "
                   "with tune.cost (eq. 25's MSE by default) and tune.constraints. Writes result.json, "
                   "history.mcap, plots.")),
    Stage("evaluate", {"report": "report.json", "report_md": "report.md", "responses": "responses.mcap"},
          ("tune", "identify", "simulate"), plots="evaluate", summary=(
              "Test the tuned loops on the ARX model and on the FD beam (a recording: the model, and tune's uncertain "
              "models as model_robustness), with and without the repeating-sequence disturbance; step metrics, "
              "margins, report.json, report.md, responses.mcap, plots.")),
    Stage("export", {"mat": "model.mat", "npz": "model.npz", "controller": "controller.json",
                     "c_header": "flexid_controller.h", "c_source": "flexid_controller.c"}, ("tune", "identify"),
          pipeline=False),
    Stage("adapt", {"report": "report.json", "report_md": "report.md", "trace": "trace.mcap"},
          ("tune", "identify", "simulate"), seeded=True, plots="adapt",
          when=lambda config: getattr(config, "adapt", None) is not None, summary=(
              "After tune (optional, needs an adapt: section): the beam picks up adapt.payload_change while it "
              "makes adapt.manoeuvres; the tuned controller fixed vs self-tuning (online RLS, tracked modes, "
              "notch/shaper re-design, gain schedule or re-tune). Writes report.json, report.md, trace.mcap, plots.")),
):
    register_stage(_stage)


def pipeline(config: Any) -> tuple[str, ...]:
    """The stages ``flexid run`` runs for ``config``, in order."""
    return tuple(s.name for s in STAGES.values() if s.pipeline and (s.when is None or s.when(config)))
