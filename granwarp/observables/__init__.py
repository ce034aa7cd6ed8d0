"""The observables: one module each, listed once here.

A module holds everything about its observable (base.Observable says what): its flag in
Plan.observables, its scene keys (read, checked and written back generically) and parameters, its
summary attributes, its device struct and `@wp.func` hooks (both strategies call them through kernels/observers.py),
its host buffers and read-back, its mergeable accumulator and the variables it writes. Adding one is
its module and one line of REGISTRY (docs/contributing.md, "Adding an observable"). Registry order is the order of the
hooks in a kernel and of the variables in a summary.
"""

from .base import Observable
from .chains import ChainsObservable, ChainStats
from .diagnostics import DiagnosticsObservable, DiagnosticStats
from .fabric import FabricObservable, FabricStats
from .floor import FloorObservable, FloorStats
from .force_distribution import ForcesObservable, ForceStats, mean_field_tail_slope
from .piles import PilesObservable, PileTable
from .response import ResponseObservable
from .stress import StressObservable, StressStats, mohr_coulomb, stress_ratio
from .widths import WidthsObservable, WidthStats

REGISTRY: tuple[Observable, ...] = (
    WidthsObservable(),
    FloorObservable(),
    DiagnosticsObservable(),
    StressObservable(),
    ForcesObservable(),
    ChainsObservable(),
    ResponseObservable(),
    FabricObservable(),
    PilesObservable(),
)


def paper_observables(model: str, geometry: str) -> dict[str, bool]:
    """flag -> on, for the paper's observables (Observable.paper): on where the model and geometry allow."""
    return {o.flag: o.refusal(model, geometry) is None for o in REGISTRY if o.paper}


__all__ = [
    "REGISTRY",
    "paper_observables",
    "Observable",
    "mohr_coulomb",
    "stress_ratio",
    "mean_field_tail_slope",
    "WidthStats",
    "FloorStats",
    "DiagnosticStats",
    "StressStats",
    "ForceStats",
    "ChainStats",
    "FabricStats",
    "PileTable",
]
