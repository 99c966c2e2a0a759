r"""The MAP fit: [`fit_map`][torch_mapirl.fitting.fit_map] and the parts a user configures.

* Records: [`MAPResult`][torch_mapirl.fitting.MAPResult] (with its [`MAPStatus`][torch_mapirl.fitting.MAPStatus])
  and the per-step [`StepInfo`][torch_mapirl.fitting.StepInfo] that callbacks receive.
* Stopping criteria for ``stopping=``: [`RelativeTolerance`][torch_mapirl.fitting.RelativeTolerance],
  [`GradientTolerance`][torch_mapirl.fitting.GradientTolerance], [`MaxSteps`][torch_mapirl.fitting.MaxSteps],
  [`Timeout`][torch_mapirl.fitting.Timeout], [`AnyOf`][torch_mapirl.fitting.AnyOf], and the base class
  [`StoppingCriterion`][torch_mapirl.fitting.StoppingCriterion] for a criterion of your own.
* Optimizers: [`default_optimizer`][torch_mapirl.fitting.default_optimizer] (L-BFGS with projection onto
  the prior's box), [`BoundedLBFGS`][torch_mapirl.fitting.BoundedLBFGS] and the shared
  [`LBFGS_DEFAULTS`][torch_mapirl.fitting.LBFGS_DEFAULTS].
* Logging, as a callback: [`TensorBoardLogger`][torch_mapirl.fitting.TensorBoardLogger] (imported on
  first use, so that ``import torch_mapirl`` does not load TensorBoard); the sampler's logger is
  [`MCMCLogger`][torch_mapirl.inference.MCMCLogger], beside the samplers.

Checkpoints (``checkpoint=``), restarts (``restarts=``) and the stationarity certificate are
arguments of ``fit_map``; their machinery stays private to this room.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torch_mapirl.fitting._fit_map import default_optimizer, fit_map
from torch_mapirl.fitting._projected import LBFGS_DEFAULTS, BoundedLBFGS
from torch_mapirl.fitting._records import MAPResult, MAPStatus, StepInfo
from torch_mapirl.fitting._stopping import (
    AnyOf,
    GradientTolerance,
    MaxSteps,
    RelativeTolerance,
    StoppingCriterion,
    Timeout,
)

if TYPE_CHECKING:  # for type checkers and the API docs; at run time they load on first use
    from torch_mapirl.fitting._logger import TensorBoardLogger


def __getattr__(name: str):
    # the logger is imported lazily so that `import torch_mapirl` does not load tensorboard
    if name in ("TensorBoardLogger", "write_series"):
        from torch_mapirl.fitting import _logger

        return getattr(_logger, name)
    raise AttributeError(f"module 'torch_mapirl.fitting' has no attribute {name!r}")


__all__ = [
    "fit_map",
    "default_optimizer",
    "BoundedLBFGS",
    "LBFGS_DEFAULTS",
    "TensorBoardLogger",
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
