r"""The parts of :func:`~torch_mapirl.fit_map`, which :mod:`torch_mapirl.map` puts together.

* :mod:`~torch_mapirl.fitting.records`: :class:`MAPStatus`, :class:`StepInfo`, :class:`MAPResult`.
* :mod:`~torch_mapirl.fitting.stopping`: stopping criteria (``rtol``, ``gtol``, step and time
  limits, and the base class for a user's ``stopping=`` criterion).
* :mod:`~torch_mapirl.fitting.checkpoint`: atomic checkpoints and resuming from them.
* :mod:`~torch_mapirl.fitting.objective`: the memoized objective and the evaluation of a point.
* :mod:`~torch_mapirl.fitting.optimizers`: trainable parameters, the box, projection, optimizers.
* :mod:`~torch_mapirl.fitting.callbacks`: callbacks, run read-only.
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
