"""Dynamic discrete choice, as an estimation package does it (layer 5).

* [`SoftChoiceLikelihood`][torch_mapirl.estimation.SoftChoiceLikelihood]: Rust's (1987) dynamic
  logit, ``Σ_n log π_soft(a_n | s_n)``, with a Newton soft solve and an adjoint gradient.
* [`estimate_transitions`][torch_mapirl.estimation.estimate_transitions] estimates ``T`` from the
  observed moves (counts, or Rust's increments);
  [`increment_transitions`][torch_mapirl.estimation.increment_transitions] builds the increment
  form for given probabilities.
* [`estimate`][torch_mapirl.estimation.estimate] fits once and returns
  [`EstimationResults`][torch_mapirl.estimation.EstimationResults]: every covariance (observed
  information, sandwich, BHHH) from that one fit, standard errors, intervals, p-values, Wald tests
  and a summary table.

Panels (``Demonstrations.from_table``, ``from_pairs``) are demonstrations and live in
[`torch_mapirl.data`][].
"""

from torch_mapirl.estimation._estimate import estimate
from torch_mapirl.estimation._results import EstimationResults, WaldTest
from torch_mapirl.estimation._scores import ChoiceScores
from torch_mapirl.estimation._soft_choice import SoftChoiceLikelihood
from torch_mapirl.estimation._transitions import TransitionEstimate, estimate_transitions, increment_transitions

__all__ = [
    "SoftChoiceLikelihood",
    "estimate_transitions",
    "increment_transitions",
    "TransitionEstimate",
    "estimate",
    "EstimationResults",
    "WaldTest",
    "ChoiceScores",
]
