"""The posterior beyond its mode: Laplace approximations and gradient MCMC (layer 5).

Pyro is imported only when a chain runs or a diagnostic is computed, so ``import torch_mapirl``
does not load it.
"""

from torch_mapirl.inference.estimates import Estimates, estimate
from torch_mapirl.inference.laplace import LaplacePosterior, laplace
from torch_mapirl.inference.mcmc import sample_posterior, whitened_potential
from torch_mapirl.inference.potential import ParameterSpace, log_posterior_function, parameter_space
from torch_mapirl.inference.samples import PosteriorSamples

__all__ = [
    "estimate",
    "Estimates",
    "laplace",
    "LaplacePosterior",
    "sample_posterior",
    "whitened_potential",
    "PosteriorSamples",
    "ParameterSpace",
    "parameter_space",
    "log_posterior_function",
]
