r"""The parts of [`fit_map`][torch_mapirl.fit_map], which [`torch_mapirl.map`][] puts together.

* [`records`][torch_mapirl.fitting.records]: [`MAPStatus`][], [`StepInfo`][], [`MAPResult`][].
* [`stopping`][torch_mapirl.fitting.stopping]: stopping criteria (``rtol``, ``gtol``, step and time
  limits, and the base class for a user's ``stopping=`` criterion).
* [`checkpoint`][torch_mapirl.fitting.checkpoint]: atomic checkpoints and resuming from them.
* [`objective`][torch_mapirl.fitting.objective]: the memoized objective and the evaluation of a point.
* [`optimizers`][torch_mapirl.fitting.optimizers]: trainable parameters, the box, projection, optimizers.
* [`callbacks`][torch_mapirl.fitting.callbacks]: callbacks, run read-only.
"""

from __future__ import annotations

from torch_mapirl.fitting.records import MAPResult, MAPStatus, StepInfo
from torch_mapirl.fitting.stopping import (
    AnyOf,
    GradientTolerance,
    MaxSteps,
    RelativeTolerance,
    StoppingCriterion,
    Timeout,
)

__all__ = [
    "MAPResult",
    "MAPStatus",
    "StepInfo",
    "StoppingCriterion",
    "RelativeTolerance",
    "GradientTolerance",
    "MaxSteps",
    "Timeout",
    "AnyOf",
]
