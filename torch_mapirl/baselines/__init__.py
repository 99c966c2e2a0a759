"""Baselines of Tables 1–2 on the library's own pieces (layer 5; they do not import each other).

So far: :class:`PolicyWalk` (BIRL MCMC). MMP, NatPM, LP-IRL and MWAL follow (issue 4).
"""

from torch_mapirl.baselines.policy_walk import PolicyWalk, PolicyWalkResult

__all__ = ["PolicyWalk", "PolicyWalkResult"]
