"""The posterior beyond its mode: Laplace approximations, MCMC kernels under one runner, the evidence (layer 5).

Pyro is imported only when a chain runs or a diagnostic is computed, so ``import torch_mapirl``
does not load it.
"""

from torch_mapirl._evaluation import Evaluation, PosteriorEvaluation
from torch_mapirl.inference._chains import run_steps
from torch_mapirl.inference._elliptical import EllipticalSlice
from torch_mapirl.inference._evidence import Evidence, log_evidence
from torch_mapirl.inference._kernels import HMC, NUTS, ChainStatistics, ChainStepper, Kernel
from torch_mapirl.inference._laplace import LaplacePosterior, laplace
from torch_mapirl.inference._mcmc import sample_posterior, whitened_potential
from torch_mapirl.inference._mcmc_logger import MCMCLogger
from torch_mapirl.inference._policy_walk import PolicyWalk, PolicyWalkStepper
from torch_mapirl.inference._potential import ParameterSpace, log_posterior_function, parameter_space
from torch_mapirl.inference._samples import PosteriorSamples

__all__ = [
    "laplace",
    "LaplacePosterior",
    "log_evidence",
    "Evidence",
    "sample_posterior",
    "Kernel",
    "NUTS",
    "HMC",
    "EllipticalSlice",
    "PolicyWalk",
    "ChainStepper",
    "PolicyWalkStepper",
    "run_steps",
    "ChainStatistics",
    "MCMCLogger",
    "whitened_potential",
    "PosteriorSamples",
    "PosteriorEvaluation",
    "Evaluation",
    "ParameterSpace",
    "parameter_space",
    "log_posterior_function",
]
