"""Expert demonstrations.

[`Demonstrations`][torch_mapirl.data.Demonstrations] holds trajectories, validated once: sample
them from an MDP and a policy (``sample``), build them from (state, action) pairs or a panel
table (``from_pairs``, ``from_table``), count them (``counts``, ``empirical_policy``,
``visitation``, ``occupancy``, ``feature_expectations``), save and load them. The transition
model estimated from observed moves lives with the rest of the econometrics, in
[`torch_mapirl.estimation`][].
"""

from torch_mapirl.data._types import Demonstrations

__all__ = ["Demonstrations"]
