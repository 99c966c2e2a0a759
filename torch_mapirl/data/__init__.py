"""Expert demonstrations, one module per job.

* :mod:`~torch_mapirl.data.types`: the :class:`Demonstrations` container and its validation;
* :mod:`~torch_mapirl.data.rollout`: seeded sampling of trajectories from an MDP and a policy;
* :mod:`~torch_mapirl.data.statistics`: empirical counts, policy, visitation, occupancy and
  feature expectations;
* :mod:`~torch_mapirl.data.serialize`: the on-disk format (save and load).

The container's methods (``sample``, ``counts``, ``occupancy``, ``save``, ...) are thin wrappers
around the functions of the other three modules.
"""

from torch_mapirl.data import rollout, serialize, statistics
from torch_mapirl.data.types import Demonstrations

__all__ = ["Demonstrations", "rollout", "serialize", "statistics"]
