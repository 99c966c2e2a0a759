"""torch_mapirl: MAP inference for Bayesian inverse reinforcement learning (Choi & Kim, NIPS 2011).

The names here are the ones a fit needs: an MDP and demonstrations, a reward model, a prior and a
likelihood, their [`LogPosterior`][torch_mapirl.LogPosterior], and what to do with it
([`fit_map`][torch_mapirl.fit_map], [`laplace`][torch_mapirl.laplace],
[`estimate`][torch_mapirl.estimate], [`sample_posterior`][torch_mapirl.sample_posterior]). The rest
lives in subpackages, one room each:

* [`torch_mapirl.qstar`][]: the Q* core (Algorithm 1's region cache and the adjoint gradient);
  read its docstring first.
* [`torch_mapirl.mdp`][]: tabular MDPs and their exact solvers (the three of the contract,
  ``value_iteration``, ``policy_iteration``, ``policy_evaluation``, are also here).
* [`torch_mapirl.likelihoods`][], [`torch_mapirl.priors`][]: the framework's pieces.
* [`torch_mapirl.fitting`][]: the MAP loop's parts (stopping criteria, records, the logger).
* [`torch_mapirl.inference`][]: Laplace, the samplers, their diagnostics, the evidence.
* [`torch_mapirl.estimation`][]: dynamic discrete choice: the soft-choice likelihood, estimated
  transitions, estimates with many covariances from one fit.
* [`torch_mapirl.data`][]: demonstrations from rollouts, pairs or panel tables.
* [`torch_mapirl.baselines`][]: PolicyWalk, MMP, MaxEnt, PlainPM, NatPM, LP-IRL, MWAL.
* [`torch_mapirl.studies`][]: resumable sweeps on worker processes or Ray.
* [`torch_mapirl.metrics`][], [`torch_mapirl.errors`][]: the paper's metrics; every exception and warning.
* ``torch_mapirl.envs``: the paper's domains and gymnasium's toy-text envs as tabular MDPs (a
  separate import, so that the core does not load gymnasium)::

    import torch_mapirl as mi
    from torch_mapirl import envs

    mdp = envs.gridworld_mdp(size=24, block=4)
    result = mi.policy_iteration(mdp, mdp.linear_reward(weight))
"""

from torch_mapirl import data, errors, estimation, fitting, inference, likelihoods, mdp, metrics, priors, qstar  # noqa: F401
from torch_mapirl._checking import validate_args
from torch_mapirl._posterior import LogPosterior
from torch_mapirl._rewards import LinearReward, ScaledReward, TabularReward
from torch_mapirl.data import Demonstrations
from torch_mapirl.estimation import SoftChoiceLikelihood, estimate
from torch_mapirl.fitting import MAPResult, MAPStatus, StepInfo, fit_map
from torch_mapirl.inference import LaplacePosterior, PosteriorSamples, laplace, sample_posterior
from torch_mapirl.likelihoods import (
    BoltzmannLikelihood,
    GameLikelihood,
    Likelihood,
    MaxEntLikelihood,
    PolicyMatchingLikelihood,
    ValueLikelihood,
)
from torch_mapirl.mdp import SolveResult, TabularMDP, policy_evaluation, policy_iteration, value_iteration
from torch_mapirl.priors import GaussianPrior, LaplacePrior, Prior, UniformPrior
from torch_mapirl.qstar import OptimalQ, optimal_q

__version__ = "0.1.0"


def __getattr__(name: str):
    # TensorBoardLogger is imported lazily so that `import torch_mapirl` does not load tensorboard.
    if name == "TensorBoardLogger":
        return fitting.TensorBoardLogger
    raise AttributeError(f"module 'torch_mapirl' has no attribute {name!r}")


__all__ = [
    "TabularMDP",
    "SolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "Demonstrations",
    "OptimalQ",
    "optimal_q",
    "LinearReward",
    "TabularReward",
    "ScaledReward",
    "Prior",
    "UniformPrior",
    "GaussianPrior",
    "LaplacePrior",
    "Likelihood",
    "BoltzmannLikelihood",
    "MaxEntLikelihood",
    "PolicyMatchingLikelihood",
    "SoftChoiceLikelihood",
    "ValueLikelihood",
    "GameLikelihood",
    "LogPosterior",
    "fit_map",
    "MAPResult",
    "MAPStatus",
    "StepInfo",
    "TensorBoardLogger",
    "laplace",
    "LaplacePosterior",
    "estimate",
    "sample_posterior",
    "PosteriorSamples",
    "validate_args",
]
