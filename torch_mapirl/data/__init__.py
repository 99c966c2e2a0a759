"""Expert demonstrations, one module per job.

* [`types`][torch_mapirl.data.types]: the [`Demonstrations`][] container and its validation;
* [`rollout`][torch_mapirl.data.rollout]: seeded sampling of trajectories from an MDP and a policy;
* [`statistics`][torch_mapirl.data.statistics]: empirical counts, policy, visitation, occupancy and
  feature expectations;
* [`serialize`][torch_mapirl.data.serialize]: the on-disk format (save and load);
* [`panel`][torch_mapirl.data.panel]: demonstrations from (state, action) pairs and panel tables;
* [`transitions`][torch_mapirl.data.transitions]: transition probabilities estimated from observed moves.

The container's methods (``sample``, ``counts``, ``occupancy``, ``save``, ...) are thin wrappers
around the functions of the other three modules.
"""

from torch_mapirl.data import panel, rollout, serialize, statistics
from torch_mapirl.data.transitions import TransitionEstimate, estimate_transitions, increment_transitions
from torch_mapirl.data.types import Demonstrations

__all__ = [
    "Demonstrations",
    "TransitionEstimate",
    "estimate_transitions",
    "increment_transitions",
    "panel",
    "rollout",
    "serialize",
    "statistics",
]
