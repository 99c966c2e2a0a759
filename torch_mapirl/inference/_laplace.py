r"""The Laplace approximation of a reward posterior at its MAP.

Inside one optimality region ``Q*`` is linear in the reward, so the log posterior is smooth
there and its Hessian is exact: ``−∇² log P(θ | X)`` at the MAP is computed through the
second-order adjoint of [`OptimalQ`][torch_mapirl.OptimalQ] (one plain and one transposed solve per
Hessian column, with the MAP region's cached factorization; no MDP is re-solved). The
approximation is ``N(θ_MAP, (−∇² log P)^{-1})``, restricted to the prior's box.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, check_fraction, check_int
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError, MapIRLError, NotPositiveDefiniteError
from torch_mapirl.fitting import MAPResult, MAPStatus, fit_map
from torch_mapirl.inference._potential import ParameterSpace, log_posterior_function, parameter_space
from torch_mapirl.inference._precision_forms import DensePrecision, LowRankPrecision

__all__ = ["LaplacePosterior", "laplace"]

# A coordinate within this fraction of the box's width of a bound counts as sitting on it.
_BOUND_RTOL = 1e-9
# The precision is kept low-rank when it has at least this many times more coordinates than rank.
_LOW_RANK_RATIO = 2
# A precision whose smallest eigenvalue is below this fraction of its largest is singular.
_SINGULAR_RTOL = 1e-10
# The result's log posterior and this posterior's at its θ may differ by rounding only (a tie
# at a kink may be broken otherwise now, which moves the value by rounding, not more).
_SAME_POSTERIOR_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class LaplacePosterior:
    r"""A Gaussian approximation ``N(θ_MAP, Σ)`` of the posterior, truncated to the prior's box.

    Coordinates of the MAP that sit on the box (``free`` is false there) are held at their bound:
    the Gaussian is that of the free coordinates, ``Σ_free = (−∇²_free log P)^{-1}``, and the
    held coordinates have zero variance.

    The precision is kept in one of two forms (``form``): a dense matrix, or — for a Boltzmann
    likelihood under a Gaussian prior with many more free coordinates than reward entries — the
    prior's diagonal plus the likelihood's low-rank term, whose draws, marginals and intervals
    cost memory linear in ``f`` (the dense ``precision``, ``covariance`` and ``scale_tril`` are
    then made only when asked for).

    Attributes:
        mean: ``(d,)`` the MAP θ.
        free: ``(d,)`` bool, the coordinates not on the box.
        low: ``(d,)`` lower bounds of the box, or ``None``.
        high: ``(d,)`` upper bounds, or ``None``.
        form: The precision: a ``DensePrecision`` or a ``LowRankPrecision``.
    """

    mean: Tensor
    free: Tensor
    low: Tensor | None
    high: Tensor | None
    form: DensePrecision | LowRankPrecision

    @property
    def precision(self) -> Tensor:
        """``(f, f)`` ``−∇² log P`` over the ``f`` free coordinates."""
        return self.form.precision

    @property
    def scale_tril(self) -> Tensor:
        """``(f, f)`` lower Cholesky factor of ``Σ_free``."""
        return self.form.scale_tril

    @property
    def low_rank(self) -> bool:
        """Whether the precision is kept as ``diag(D) + F Fᵀ``."""
        return isinstance(self.form, LowRankPrecision)

    @property
    def covariance(self) -> Tensor:
        """``(d, d)`` covariance: ``Σ_free`` on the free coordinates, zero rows for held ones."""
        d = self.mean.numel()
        out = torch.zeros(d, d, dtype=self.mean.dtype, device=self.mean.device)
        index = self.free.nonzero().squeeze(-1)
        out[index[:, None], index[None, :]] = self.form.covariance()
        return out

    @property
    def distribution(self) -> torch.distributions.MultivariateNormal:
        """The untruncated Gaussian of the free coordinates (``loc = mean[free]``).

        Raises:
            ArgumentError: Every coordinate sits on the prior's box, so there is no Gaussian.
        """
        if not bool(self.free.any()):
            raise ArgumentError(
                "every coordinate of the MAP sits on the prior's box (free is all false): the Laplace approximation "
                "is the point mass at the MAP, with no Gaussian part"
            )
        return torch.distributions.MultivariateNormal(self.mean[self.free], scale_tril=self.scale_tril)

    def marginal_std(self) -> Tensor:
        """``(d,)`` standard deviation of each coordinate's Gaussian marginal (0 where held)."""
        out = torch.zeros_like(self.mean)
        out[self.free] = self.form.variances().clamp_min(0).sqrt()
        return out

    def credible_interval(self, level: float = 0.95) -> tuple[Tensor, Tensor]:
        """Central interval of each coordinate's Gaussian marginal, truncated to the box.

        The marginal ``N(m_i, s_i²)`` is restricted to ``[low_i, high_i]`` and its
        ``(1 ± level)/2`` quantiles are returned, so an interval never leaves the box.

        Args:
            level: Probability mass in (0, 1).

        Returns:
            ``(lower, upper)``, each ``(d,)``.

        Raises:
            ArgumentError: ``level`` outside (0, 1).
        """
        level = check_fraction(level, "level")
        std = self.marginal_std()
        normal = torch.distributions.Normal(torch.zeros_like(self.mean), torch.ones_like(self.mean))
        spread = std.clamp_min(torch.finfo(std.dtype).tiny)
        a = normal.cdf((self.low - self.mean) / spread) if self.low is not None else torch.zeros_like(std)
        b = normal.cdf((self.high - self.mean) / spread) if self.high is not None else torch.ones_like(std)
        edge = (1.0 - level) / 2
        lower = self.mean + std * normal.icdf((a + edge * (b - a)).clamp(1e-300, 1 - 1e-16))
        upper = self.mean + std * normal.icdf((a + (1 - edge) * (b - a)).clamp(1e-300, 1 - 1e-16))
        return lower, upper

    def sample(self, num_samples: int, generator: torch.Generator | None = None, *, max_rounds: int = 1000) -> Tensor:
        """Draws from the Gaussian truncated to the box, by rejection.

        Args:
            num_samples: Number of draws n ≥ 1.
            generator: The only source of randomness, a ``torch.Generator`` or an int seed
                (``None`` uses torch's global generator).
            max_rounds: Rejection rounds before giving up.

        Returns:
            ``(n, d)`` draws (held coordinates at their bound).

        Raises:
            ArgumentError: ``num_samples`` < 1, or ``generator`` is neither a generator nor an int.
            MapIRLError: Fewer than n draws fell in the box after ``max_rounds`` rounds.
        """
        check_int(num_samples, "num_samples")
        generator = None if generator is None else as_generator(generator)
        kept, count = [], 0
        for _ in range(max_rounds):
            draws = self.mean.expand(num_samples, -1).clone()
            draws[:, self.free] += self.form.draw(num_samples, generator)
            inside = torch.ones(num_samples, dtype=torch.bool)
            if self.low is not None:
                inside = ((draws >= self.low) & (draws <= self.high)).all(-1)
            kept.append(draws[inside])
            count += int(inside.sum())
            if count >= num_samples:
                return torch.cat(kept)[:num_samples]
        raise MapIRLError(f"only {count} of {num_samples} draws fell inside the box after {max_rounds} rounds")


def laplace(posterior: LogPosterior, result: MAPResult | None = None) -> LaplacePosterior:
    r"""The Laplace approximation ``N(θ_MAP, (−∇² log P(θ | X))^{-1})`` of a posterior.

    The Hessian is exact (second-order adjoint through ``Q*``) and taken in the MAP's own
    optimality region. A MAP on the prior's box uses the Hessian of the **free coordinates**
    only: coordinates on a bound are held there (the posterior's mass sits against the wall,
    where a Gaussian in that direction would not be the local shape).

    Args:
        posterior: The posterior; its reward model's parameters are left unchanged unless a fit
            is run.
        result: A [`MAPResult`][torch_mapirl.MAPResult] of this posterior; when omitted,
            [`fit_map`][torch_mapirl.fit_map] runs first with its defaults.

    Returns:
        The [`LaplacePosterior`][].

    Raises:
        ArgumentError: ``result`` is not a ``MAPResult``, does not match the posterior's
            parameter count, has status ``NO_MAXIMUM``, is not certified stationary
            (``result.certified``; it names the measure), lies outside the prior's box, or
            belongs to another posterior (its log posterior differs from this one's at its θ).
        NotPositiveDefiniteError: ``−∇² log P`` over the free coordinates is not positive
            definite (the message gives its smallest eigenvalue).
    """
    space = parameter_space(posterior)
    if result is None:
        result = fit_map(posterior)
    if not isinstance(result, MAPResult):
        raise ArgumentError(f"result must be a MAPResult of fit_map or None; got {type(result).__name__}")
    if result.status == MAPStatus.NO_MAXIMUM:
        raise ArgumentError(
            "the fit found no maximum (status no_maximum: θ runs off to infinity under a flat prior), "
            "so there is no mode to approximate around; use a proper prior"
        )
    theta = result.weight.detach().reshape(-1).to(space.dtype)
    if theta.numel() != space.dimension:
        raise ArgumentError(f"result has {theta.numel()} parameters; the posterior has {space.dimension}")
    _check_mode(posterior, result, theta, space)
    free = _free_coordinates(theta, space)
    evaluation = PosteriorEvaluation(posterior)
    form = _low_rank_form(evaluation, theta, free)
    if form is None:
        hessian = evaluation.hessian(theta)  # closed where the pieces state their curvature
        precision = -hessian[free][:, free]
        form = DensePrecision(precision, _covariance_factor(precision))
    return LaplacePosterior(theta, free, space.low, space.high, form)


def _low_rank_form(evaluation: PosteriorEvaluation, theta: Tensor, free: Tensor) -> LowRankPrecision | None:
    """``diag(D) + F Fᵀ`` over the free coordinates where it is smaller than the matrix and well posed."""
    factors = evaluation.precision_factors(theta)
    if factors is None:
        return None
    diagonal, factor = factors[0][free], factors[1][free]
    if factor.shape[1] * _LOW_RANK_RATIO > factor.shape[0] or not bool((diagonal > 0).all()):
        return None  # few coordinates (the matrix is as cheap), or a flat prior direction
    # P's eigenvalues lie in [min D, max D + ‖F‖²]: conditioning within the rule, or the dense check decides
    largest = float(diagonal.max()) + float(torch.linalg.eigvalsh(factor.T @ factor)[-1])
    if float(diagonal.min()) <= _SINGULAR_RTOL * largest:
        return None
    return LowRankPrecision(diagonal, factor)


def _check_mode(posterior: LogPosterior, result: MAPResult, theta: Tensor, space: ParameterSpace) -> None:
    """Refuse a result that is not a certified mode of this posterior, inside its box."""
    if not result.certified:
        measure = "no stationarity measure" if result.stationarity is None else result.stationarity.describe()
        raise ArgumentError(
            f"result is not certified stationary (status {result.status.value}; {measure}), so its θ is not "
            "known to be a mode and the Laplace approximation around it would be meaningless; fit to convergence "
            "(fit_map with its default certify=True and more max_steps) and pass that result"
        )
    if space.bounded:
        outside = (theta < space.low) | (theta > space.high)
        if bool(outside.any()):
            index = int(outside.nonzero()[0])
            raise ArgumentError(
                f"result.weight[{index}] = {float(theta[index])} lies outside the prior's box "
                f"[{float(space.low[index])}, {float(space.high[index])}] (a fit with project=False?): "
                "the posterior has no mass there"
            )
    with torch.no_grad():
        value = float(log_posterior_function(posterior, space)(theta))
    if not abs(value - result.log_posterior) <= _SAME_POSTERIOR_RTOL * max(1.0, abs(value)):
        raise ArgumentError(
            f"result.log_posterior is {result.log_posterior!r} but this posterior at result.weight is {value!r}: "
            "the result belongs to another posterior (another MDP, data, prior or likelihood of the same size)"
        )


def _free_coordinates(theta: Tensor, space: ParameterSpace) -> Tensor:
    """``(d,)`` bool: the coordinates of θ not on the box."""
    if not space.bounded:
        return torch.ones_like(theta, dtype=torch.bool)
    tolerance = _BOUND_RTOL * (space.high - space.low)
    return (theta > space.low + tolerance) & (theta < space.high - tolerance)


def _covariance_factor(precision: Tensor) -> Tensor:
    r"""Lower Cholesky factor of ``precision^{-1}``, or a clear error when it is not PD."""
    if precision.numel() == 0:
        return precision
    eigenvalues = torch.linalg.eigvalsh(precision)
    factor, info = torch.linalg.cholesky_ex(precision)
    # a pivot of rounding size is a flat direction (e.g. a reward shift the likelihood ignores)
    if int(info) != 0 or float(eigenvalues[0]) <= _SINGULAR_RTOL * float(eigenvalues[-1].abs()):
        smallest = float(eigenvalues[0])
        raise NotPositiveDefiniteError(
            f"the precision −∇² log posterior at the MAP is not positive definite: smallest eigenvalue "
            f"{smallest:.6g} over {precision.shape[0]} free coordinates (the point may not be a maximum, "
            "or may sit on an optimality-region boundary)"
        )
    # Σ = (L Lᵀ)^{-1} from the factor of P, then Σ's own lower factor for sampling
    identity = torch.eye(precision.shape[0], dtype=precision.dtype, device=precision.device)
    covariance = torch.cholesky_solve(identity, factor)
    return torch.linalg.cholesky((covariance + covariance.T) / 2)
