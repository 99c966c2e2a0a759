"""Expert demonstrations, one module per job.

* :mod:`~torch_mapirl.data.types`: the :class:`Demonstrations` container and its validation;
* :mod:`~torch_mapirl.data.rollout`: seeded sampling of trajectories from an MDP and a policy;
* :mod:`~torch_mapirl.data.statistics`: empirical counts, policy, visitation, occupancy and
  feature expectations;
* :mod:`~torch_mapirl.data.serialize`: the on-disk format (save and load);
* :mod:`~torch_mapirl.data.panel`: demonstrations from (state, action) pairs and panel tables;
* :mod:`~torch_mapirl.data.transitions`: transition probabilities estimated from observed moves.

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
