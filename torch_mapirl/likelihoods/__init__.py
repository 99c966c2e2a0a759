"""Likelihoods ``P(X | R) ∝ exp(β f(X; R))`` of the paper's framework (Table 1; docs/math.md, Likelihoods)."""

from torch_mapirl.likelihoods._base import LIBRARY_HOOKS, Likelihood  # noqa: F401 (LIBRARY_HOOKS: a seam)
from torch_mapirl.likelihoods._boltzmann import BoltzmannLikelihood
from torch_mapirl.likelihoods._choice import ChoiceLikelihood
from torch_mapirl.likelihoods._game import GameLikelihood
from torch_mapirl.likelihoods._horizon import horizon_steps
from torch_mapirl.likelihoods._maxent import MaxEntLikelihood
from torch_mapirl.likelihoods._policy_matching import PolicyMatchingLikelihood
from torch_mapirl.likelihoods._value import ValueLikelihood

__all__ = [
    "Likelihood",
    "BoltzmannLikelihood",
    "MaxEntLikelihood",
    "PolicyMatchingLikelihood",
    "ValueLikelihood",
    "GameLikelihood",
]
