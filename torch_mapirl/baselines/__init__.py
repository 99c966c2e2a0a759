"""Baselines of Tables 1–2 on the library's own pieces (layer 5; they do not import each other).

[`PolicyWalk`][] (BIRL MCMC), [`mmp`][], [`natpm`][] (and PlainPM as ``natural=False``),
[`lp_irl`][] and [`mwal`][]. MaxEnt and PlainPM of Table 2 are also ``fit_map``
configurations (MAP-E-U, MAP-J-U; see `table2`).
"""

from torch_mapirl.baselines._lp_irl import LPIRLResult, lp_irl
from torch_mapirl.baselines._mmp import MMPResult, mmp
from torch_mapirl.baselines._mwal import MWALResult, mwal
from torch_mapirl.baselines._natpm import NatPMResult, natpm, policy_matching_step
from torch_mapirl.baselines._policy_walk import PolicyWalk, PolicyWalkResult

__all__ = [
    "PolicyWalk",
    "PolicyWalkResult",
    "mmp",
    "MMPResult",
    "natpm",
    "NatPMResult",
    "policy_matching_step",
    "lp_irl",
    "LPIRLResult",
    "mwal",
    "MWALResult",
]
