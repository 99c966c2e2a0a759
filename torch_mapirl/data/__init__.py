"""Expert demonstrations and the transition model estimated from them.

[`Demonstrations`][torch_mapirl.data.Demonstrations] holds trajectories, validated once: sample
them from an MDP and a policy (``sample``), build them from (state, action) pairs or a panel
table (``from_pairs``, ``from_table``), count them (``counts``, ``empirical_policy``,
``visitation``, ``occupancy``, ``feature_expectations``), save and load them.
[`estimate_transitions`][torch_mapirl.data.estimate_transitions] estimates ``T`` from the observed
moves (counts, or Rust's increments); [`increment_transitions`][torch_mapirl.data.increment_transitions]
builds the increment form for given probabilities.
"""

from torch_mapirl.data._transitions import TransitionEstimate, estimate_transitions, increment_transitions
from torch_mapirl.data._types import Demonstrations

__all__ = [
    "Demonstrations",
    "TransitionEstimate",
    "estimate_transitions",
    "increment_transitions",
]
