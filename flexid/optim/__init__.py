"""Optimisers that minimise a vectorised cost over a box, and the ``OPTIMIZERS`` registry.

Adding an optimiser: write a module with its settings model (a :class:`~flexid.schema.Section`)
and a function ``run(f, lower, upper, settings, rng, callback) → OptimResult``, and add one
:func:`register_optimizer` line below (or call it from your own code before the config is
validated). ``tune.optimizers`` and the ``tune.<name>`` section then accept it, and the tune
and evaluate stages, the plots and the report take it by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from flexid.optim.base import (
    History,
    Objective,
    OptimResult,
    box_bounds,
    evaluate_batch,
    unstable_from,
)
from flexid.registry import Registry
from flexid.schema import Section

__all__ = ["OPTIMIZERS", "Optimizer", "register_optimizer", "History", "Objective", "OptimResult",
           "box_bounds", "evaluate_batch", "unstable_from"]


@dataclass(frozen=True)
class Optimizer:
    """One registered optimiser.

    Attributes
    ----------
    run : callable
        ``run(f, lower, upper, settings, rng, callback) → OptimResult``.
    settings : type[Section]
        Model of the ``tune.<name>`` section; must have a ``generation_count`` property.
    label : str
        Name in plots and reports ("GA").
    stream : int
        Spawn key of the optimiser's random stream under the run seed (fixed per name, so
        adding an optimiser never changes another's draws).
    """

    run: Callable[..., OptimResult]
    settings: type[Section]
    label: str
    stream: int


OPTIMIZERS: Registry[Optimizer] = Registry("optimizer")


def register_optimizer(name: str, run: Callable[..., OptimResult], settings: type[Section], label: str,
                       stream: int, *, replace: bool = False) -> Optimizer:
    """Register an optimiser under ``name`` (the key in ``tune.optimizers`` and ``result.json``)."""
    used = {o.stream: n for n, o in OPTIMIZERS.items() if n != name}
    if stream in used:
        raise ValueError(f"random stream {stream} is already used by optimizer {used[stream]!r}")
    return OPTIMIZERS.register(name, Optimizer(run, settings, label, stream), replace=replace)


def _register_builtins() -> None:
    from flexid.optim.de import DESettings, run_de
    from flexid.optim.ga import GASettings, run_ga
    from flexid.optim.pso import PSOSettings, run_pso

    register_optimizer("ga", run_ga, GASettings, "GA", stream=1)
    register_optimizer("pso", run_pso, PSOSettings, "PSO", stream=2)
    register_optimizer("de", run_de, DESettings, "DE", stream=3)


_register_builtins()
