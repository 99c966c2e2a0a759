"""Likelihoods ``P(X | R) ∝ exp(β f(X; R))`` of the paper's framework (Table 1; docs/math.md, Likelihoods)."""

from torch_mapirl.likelihoods.base import Likelihood
from torch_mapirl.likelihoods.boltzmann import BoltzmannLikelihood
from torch_mapirl.likelihoods.game import GameLikelihood
from torch_mapirl.likelihoods.maxent import MaxEntLikelihood
from torch_mapirl.likelihoods.policy_matching import PolicyMatchingLikelihood
from torch_mapirl.likelihoods.soft_choice import SoftChoiceLikelihood
from torch_mapirl.likelihoods.value import ValueLikelihood

__all__ = [
    "Likelihood",
    "BoltzmannLikelihood",
    "MaxEntLikelihood",
    "PolicyMatchingLikelihood",
    "ValueLikelihood",
    "GameLikelihood",
    "SoftChoiceLikelihood",
]
