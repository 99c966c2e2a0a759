"""torch_mapirl: MAP inference for Bayesian inverse reinforcement learning (Choi & Kim, NIPS 2011).

The public API: the names users need to build an MDP, a posterior and a fit. Building blocks
behind them (the linear-solve backends, the policy-evaluation seam, the checked-reward value)
are reachable from their subpackages, e.g. ``torch_mapirl.mdp.SparseLU``.
``torch_mapirl.envs`` (gymnasium domains) is a separate import so that the core library does
not load gymnasium::

    import torch_mapirl as mi
    from torch_mapirl import envs

    mdp = envs.gridworld_mdp(size=24, block=4)
    result = mi.policy_iteration(mdp, mdp.linear_reward(weight))
"""

from torch_mapirl import mdp, metrics
from torch_mapirl.demonstrations import Demonstrations
from torch_mapirl.errors import (
    ArgumentError,
    ConvergenceWarning,
    DemonstrationError,
    FileFormatError,
    MapIRLError,
    MDPTypeError,
    MDPValidationError,
    NoMaximumWarning,
    NonFiniteError,
    NotPositiveDefiniteError,
    SamplerWarning,
    SolverError,
)
from torch_mapirl.inference import LaplacePosterior, PosteriorSamples, estimate, laplace, sample_posterior
from torch_mapirl.likelihoods import (
    BoltzmannLikelihood,
    GameLikelihood,
    Likelihood,
    MaxEntLikelihood,
    PolicyMatchingLikelihood,
    SoftChoiceLikelihood,
    ValueLikelihood,
)
from torch_mapirl.map import MAPResult, MAPStatus, StepInfo, default_optimizer, fit_map
from torch_mapirl.mdp import (
    Factorization,
    SoftSolveResult,
    SolveResult,
    TabularMDP,
    factorize,
    factorize_policy,
    greedy_policy,
    policy_evaluation,
    policy_iteration,
    q_from_values,
    soft_value_iteration,
    state_action_occupancy,
    state_occupancy,
    value_iteration,
)
from torch_mapirl.posterior import LogPosterior
from torch_mapirl.priors import GaussianPrior, LaplacePrior, Prior, UniformPrior
from torch_mapirl.rewards import LinearReward, TabularReward
from torch_mapirl.solve import CacheInfo, OptimalQ, optimal_q

__version__ = "0.1.0"


def __getattr__(name: str):
    # TensorBoardLogger is imported lazily so that `import torch_mapirl` does not load tensorboard.
    if name == "TensorBoardLogger":
        from torch_mapirl.logger import TensorBoardLogger

        return TensorBoardLogger
    raise AttributeError(f"module 'torch_mapirl' has no attribute {name!r}")


__all__ = [
    "__version__",
    "TabularMDP",
    "SolveResult",
    "SoftSolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "greedy_policy",
    "q_from_values",
    "factorize_policy",
    "state_occupancy",
    "state_action_occupancy",
    "Factorization",
    "factorize",
    "Demonstrations",
    "OptimalQ",
    "optimal_q",
    "CacheInfo",
    "LinearReward",
    "TabularReward",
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
    "default_optimizer",
    "laplace",
    "estimate",
    "LaplacePosterior",
    "sample_posterior",
    "PosteriorSamples",
    "TensorBoardLogger",
    "mdp",
    "metrics",
    "MapIRLError",
    "MDPValidationError",
    "MDPTypeError",
    "ArgumentError",
    "DemonstrationError",
    "SolverError",
    "NonFiniteError",
    "NotPositiveDefiniteError",
    "FileFormatError",
    "NoMaximumWarning",
    "ConvergenceWarning",
    "SamplerWarning",
]
