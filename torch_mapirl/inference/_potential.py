r"""The potential of the gradient samplers: the whitened, unconstrained log posterior, and its value alone.

[`WhitenedPotential`][] maps Pyro's ``z`` to ``u = center + W z`` and the prior's box through a
bijection, and evaluates ``log P(θ(u) | X)`` through the posterior's one evaluation
(``torch_mapirl._evaluation``: closed forms where the pieces state them, autograd elsewhere),
whose value alone serves a slice or Metropolis test. ``ParameterSpace``, ``parameter_space`` and
``log_posterior_function`` live beside that evaluation and are re-exported here.
"""

from __future__ import annotations

import math

from torch import Tensor
from torch.distributions import biject_to, constraints

from torch_mapirl._evaluation import ParameterSpace, PosteriorEvaluation, log_posterior_function, parameter_space
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import NonFiniteError

__all__ = ["ParameterSpace", "parameter_space", "log_posterior_function", "WhitenedPotential"]  # the first three: seams


class WhitenedPotential:
    r"""``z ↦ −log p(u(z))``: the negative log density of the whitened, unconstrained parameters.

    Args:
        posterior: The posterior.
        space: Its [`ParameterSpace`][].
        center: ``(d,)`` the ``u`` at ``z = 0``.
        whitening: ``(d, d)`` ``W`` in ``u = center + W z`` (identity when ``None``).
    """

    def __init__(self, posterior: LogPosterior, space: ParameterSpace, center: Tensor, whitening: Tensor | None):
        self.space = space
        self.log_posterior = log_posterior_function(posterior, space)
        # value and gradient in one pass where the pieces state closed forms (once differentiable:
        # the Hessian at the mode is the evaluation's own); also the value alone, for a slice test
        self.evaluation = PosteriorEvaluation(posterior)
        self.one_pass_log_posterior = self.evaluation.function()
        self.likelihood, self.prior = posterior.likelihood, posterior.prior
        self.transform = biject_to(constraints.interval(space.low, space.high)) if space.bounded else None
        self.center = center
        self.whitening = whitening
        self.calls = 0

    def theta_of_u(self, u: Tensor) -> Tensor:
        """θ of unconstrained ``u``."""
        return u if self.transform is None else self.transform(u)

    def u_of_theta(self, theta: Tensor) -> Tensor:
        """Unconstrained ``u`` of θ (θ strictly inside the box)."""
        return theta if self.transform is None else self.transform.inv(theta)

    def u_of_z(self, z: Tensor) -> Tensor:
        """``u = center + W z``."""
        return self.center + (z if self.whitening is None else z @ self.whitening.T)

    def log_density_u(self, u: Tensor, *, one_pass: bool = False) -> Tensor:
        """``log P(θ(u) | X) + log|dθ/du|``.

        Args:
            u: Unconstrained parameters.
            one_pass: Evaluate through the posterior's evaluation (value and gradient in one
                pass, once differentiable) rather than through the modules (any order).
        """
        theta = self.theta_of_u(u)
        value = (self.one_pass_log_posterior if one_pass else self.log_posterior)(theta)
        if self.transform is not None:
            value = value + self.transform.log_abs_det_jacobian(u, theta).sum()
        return value

    def log_posterior_value(self, theta: Tensor) -> float:
        """``log P(θ | X)`` as a float, without its gradient (no adjoint solve).

        ``−∞`` outside the prior's box, where a slice sampler's test must fail.

        Raises:
            NonFiniteError: The log posterior is NaN or ``+∞``, or ``−∞`` inside the box.
        """
        self.calls += 1
        if not bool(self.space.inside(theta)):
            return -math.inf
        number = float(self.evaluation(theta, gradient=False).log_posterior)
        if not math.isfinite(number):
            raise self._non_finite(number, theta)
        return number

    def __call__(self, params: dict) -> Tensor:
        """Pyro's potential: ``−log p(u(z))`` for ``params = {"z": z}``.

        Raises:
            NonFiniteError: The log density is NaN or infinite (θ and the call are named).
        """
        self.calls += 1
        z = params["z"]
        value = self.log_density_u(self.u_of_z(z), one_pass=True)
        number = float(value.detach())
        if not math.isfinite(number):
            raise self._non_finite(number, self.theta_of_u(self.u_of_z(z.detach())))
        return -value

    def _non_finite(self, number: float, theta: Tensor) -> NonFiniteError:
        """The error naming a non-finite log posterior, the call that met it and θ."""
        return NonFiniteError(
            f"the log posterior is {number} at potential call {self.calls} "
            f"(θ[:5] = {theta[:5].tolist()}); the potential must stay finite"
        )
