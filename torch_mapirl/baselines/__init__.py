"""Baselines of Tables 1–2 on the library's own pieces (layer 5; they do not import each other).

So far: :class:`PolicyWalk` (BIRL MCMC), :func:`mmp`, :func:`natpm` and :func:`mwal`; LP-IRL and
the Table 2 study follow (issue 4).
"""

from torch_mapirl.baselines.mmp import MMPResult, mmp
from torch_mapirl.baselines.mwal import MWALResult, mwal
from torch_mapirl.baselines.natpm import NatPMResult, natpm, policy_matching_step
from torch_mapirl.baselines.policy_walk import PolicyWalk, PolicyWalkResult

__all__ = [
    "PolicyWalk",
    "PolicyWalkResult",
    "mmp",
    "MMPResult",
    "natpm",
    "NatPMResult",
    "policy_matching_step",
    "mwal",
    "MWALResult",
]
