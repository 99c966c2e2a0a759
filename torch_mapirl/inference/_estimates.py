r"""Point estimates with standard errors, the way an estimation package reports them.

Under a flat prior (``LogPosterior(model, None, likelihood)``) [`fit_map`][torch_mapirl.fit_map] is
maximum likelihood and [`estimate`][] reports:

* ``covariance="observed"``: the inverse observed information ``(−∇² log L(θ̂))^{-1}``, the
  Laplace covariance at the MLE. It is the asymptotic covariance when the model is right.
* ``covariance="robust"``: the sandwich ``H^{-1} B H^{-1}`` with ``H = −∇² log L(θ̂)`` and
  ``B = Σ_c s_c s_cᵀ``, ``s_c`` the score of cluster ``c`` — by default each trajectory (each unit
  of a panel), whose choices may be correlated; ``cluster=None`` scores every choice alone. It
  stays valid when the choice model is misspecified (White 1982).
* ``covariance="opg"``: ``B^{-1}``, the outer product of the scores (BHHH), what Rust (1987)
  reports; it equals the other two asymptotically when the model is right.

With a proper prior the same numbers are the Laplace posterior's mean and standard deviations.
Either way the transitions are taken as known: in a two-stage estimate (transitions first,
[`estimate_transitions`][torch_mapirl.data.estimate_transitions]) the errors ignore the first stage's noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._arguments import check_fraction
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting import MAPResult
from torch_mapirl.inference._laplace import laplace
from torch_mapirl.inference._potential import parameter_space
from torch_mapirl.likelihoods import ChoiceLikelihood

__all__ = ["Estimates", "estimate"]

_COVARIANCES = ("observed", "robust", "opg")
_CLUSTERS = ("trajectory", None)


@dataclass(frozen=True)
class Estimates:
    """Estimates of θ with their covariance, ready to print (``print(estimates)``).

    Attributes:
        names: One name per coordinate of θ.
        estimate: ``(d,)`` θ̂.
        covariance: ``(d, d)`` estimated covariance of θ̂ (zero rows for coordinates held on a box).
        log_likelihood: ``log L(θ̂)``, the likelihood term alone.
        num_observations: The number of observed choices (state-action pairs).
        num_clusters: The number of clusters of a robust covariance, else ``None``.
        covariance_type: ``"observed information"``, ``"robust (sandwich, ...)"`` or ``"Laplace posterior"``.
        likelihood: The likelihood's class name.
        certified: Whether θ̂ is a certified stationary point.
    """

    names: tuple[str, ...]
    estimate: Tensor
    covariance: Tensor
    log_likelihood: float
    num_observations: int
    num_clusters: int | None
    covariance_type: str
    likelihood: str
    certified: bool

    @property
    def standard_errors(self) -> Tensor:
        """``(d,)`` square roots of the covariance's diagonal."""
        return self.covariance.diagonal().clamp_min(0).sqrt()

    @property
    def z_values(self) -> Tensor:
        """``(d,)`` θ̂ / SE (NaN where the SE is 0)."""
        errors = self.standard_errors
        return torch.where(errors > 0, self.estimate / errors, torch.full_like(errors, math.nan))

    @property
    def p_values(self) -> Tensor:
        """``(d,)`` two-sided normal p-values of θ = 0."""
        return torch.erfc(self.z_values.abs() / math.sqrt(2.0))

    def confidence_interval(self, level: float = 0.95) -> tuple[Tensor, Tensor]:
        """Normal (Wald) intervals ``θ̂ ± z_{(1+level)/2}·SE``.

        Args:
            level: Coverage in (0, 1).

        Returns:
            ``(lower, upper)``, each ``(d,)``.

        Raises:
            ArgumentError: ``level`` outside (0, 1).
        """
        level = check_fraction(level, "level")
        quantile = math.sqrt(2.0) * float(torch.erfinv(torch.tensor(level, dtype=torch.float64)))
        spread = quantile * self.standard_errors
        return self.estimate - spread, self.estimate + spread

    def summary(self, level: float = 0.95, *, title: str | None = None) -> str:
        """A statsmodels-style table: model facts, then coef, std err, z, P>|z| and the interval."""
        lower, upper = self.confidence_interval(level)
        width = max(12, *(len(n) for n in self.names))
        edge = (1.0 - level) / 2
        head = (
            f"{'':<{width}}{'coef':>12}{'std err':>11}{'z':>9}{'P>|z|':>9}{f'[{edge:.3f}':>12}{f'{1 - edge:.3f}]':>11}"
        )
        facts = [
            ("Likelihood:", self.likelihood, "Log-likelihood:", f"{self.log_likelihood:.5f}"),
            ("Observations:", str(self.num_observations), "Parameters:", str(len(self.names))),
            ("Certified:", "yes" if self.certified else "no", "Clusters:", str(self.num_clusters or "—")),
        ]
        left = max(len(b) for _, b, _, _ in facts) + 2
        right = max(len(d) for _, _, _, d in facts)
        size = max(len(head), 14 + left + 16 + right, 14 + len(self.covariance_type))
        rule = "=" * size
        lines = [(title or "Estimates").center(size), rule]
        lines += [f"{a:<14}{b:<{left}}{c:<16}{d:>{right}}" for a, b, c, d in facts]
        lines += [f"{'Covariance:':<14}{self.covariance_type}", rule, head, "-" * size]
        for i, name in enumerate(self.names):
            values = (self.estimate[i], self.standard_errors[i], self.z_values[i], self.p_values[i], lower[i], upper[i])
            e, s, z, p, lo, hi = (float(v) for v in values)
            lines.append(f"{name:<{width}}{e:>12.4f}{s:>11.3f}{z:>9.3f}{p:>9.3f}{lo:>12.3f}{hi:>11.3f}")
        lines.append(rule)
        return "\n".join(lines)

    def __str__(self) -> str:
        """[`summary`][] at 95%."""
        return self.summary()


def estimate(
    posterior: LogPosterior,
    result: MAPResult | None = None,
    *,
    covariance: str = "observed",
    cluster: str | None = "trajectory",
    names=None,
) -> Estimates:
    r"""θ̂ with standard errors: the MLE under a flat prior, the Laplace posterior under a prior.

    Args:
        posterior: The posterior (``prior=None`` for maximum likelihood); its likelihood must sum
            over the data (``aggregate="sum"``).
        result: Its [`MAPResult`][torch_mapirl.MAPResult]; [`fit_map`][torch_mapirl.fit_map] runs when omitted.
        covariance: ``"observed"`` (inverse observed information), ``"robust"`` (sandwich) or
            ``"opg"`` (inverse outer product of the scores, BHHH); the last two under a flat prior
            only, for a likelihood with ``log_choice_probabilities``.
        cluster: For ``"robust"`` and ``"opg"``: ``"trajectory"`` (each trajectory or panel unit one cluster) or
            ``None`` (each choice alone).
        names (Sequence[str] | None): One name per coordinate of θ (default: the parameter names with indices).

    Returns:
        The [`Estimates`][].

    Raises:
        ArgumentError: An unknown option, a likelihood that averages (``aggregate="mean"``), names
            of the wrong number, a robust covariance under a prior or for a likelihood without
            per-choice terms, or a result [`laplace`][torch_mapirl.laplace] refuses (not certified,
            no maximum, another posterior).
        NotPositiveDefiniteError: ``−∇² log L`` is singular at θ̂ (a coordinate the data do not identify).
    """
    if covariance not in _COVARIANCES:
        raise ArgumentError(f"covariance must be one of {_COVARIANCES}; got {covariance!r}")
    if cluster not in _CLUSTERS:
        raise ArgumentError(f"cluster must be 'trajectory' or None; got {cluster!r}")
    likelihood = posterior.likelihood if isinstance(posterior, LogPosterior) else None
    if likelihood is not None and getattr(likelihood, "aggregate", "sum") != "sum":
        raise ArgumentError(
            "standard errors need the log-likelihood of all the data: build the likelihood with aggregate='sum' "
            f"(this one has aggregate={likelihood.aggregate!r}, which divides its curvature by the data's size)"
        )
    space = parameter_space(posterior)
    labels = _names(names, space)
    gaussian = laplace(posterior, result)
    theta = gaussian.mean
    with torch.no_grad():
        log_likelihood = float(likelihood(_reward(posterior, space, theta)))
    clusters = None
    if covariance == "observed":
        matrix, kind = gaussian.covariance, "observed information" if posterior.prior is None else "Laplace posterior"
    else:
        matrix, clusters = _score_covariance(posterior, space, gaussian, cluster, sandwich=covariance == "robust")
        kind = "robust (sandwich" if covariance == "robust" else "outer product of scores (BHHH"
        kind += ", clustered by trajectory)" if cluster else ")"
    return Estimates(
        names=labels,
        estimate=theta,
        covariance=matrix,
        log_likelihood=log_likelihood,
        num_observations=likelihood.demonstrations.total_steps,
        num_clusters=clusters,
        covariance_type=kind,
        likelihood=type(likelihood).__name__,
        certified=True,  # laplace refused anything else
    )


def _names(names, space) -> tuple[str, ...]:
    if names is None:  # one parameter tensor: its name with indices (e.g. weight[0]); several: theta[i]
        if space.dimension == 1:
            return (space.names[0],)
        stem = space.names[0] if len(space.names) == 1 else "theta"
        return tuple(f"{stem}[{i}]" for i in range(space.dimension))
    names = tuple(str(n) for n in names)
    if len(names) != space.dimension:
        raise ArgumentError(f"names must hold {space.dimension} names, one per parameter; got {len(names)}")
    return names


def _reward(posterior: LogPosterior, space, theta: Tensor) -> Tensor:
    return torch.func.functional_call(posterior.reward_model, space.unflatten(theta), ())


def _score_covariance(posterior: LogPosterior, space, gaussian, cluster, *, sandwich: bool) -> tuple[Tensor, int]:
    """``H^{-1} B H^{-1}`` (or ``B^{-1}``) over the free coordinates, and the number of clusters."""
    likelihood = posterior.likelihood
    if posterior.prior is not None:
        raise ArgumentError("covariance='robust' and 'opg' are maximum-likelihood covariances: use prior=None")
    if not isinstance(likelihood, ChoiceLikelihood):
        raise ArgumentError(
            "covariance='robust' and 'opg' need per-choice log-likelihood terms, which "
            f"{type(likelihood).__name__} does not have (BoltzmannLikelihood and SoftChoiceLikelihood do); "
            "use covariance='observed'"
        )
    scores = _pair_scores(posterior, space, gaussian.mean)  # (pairs, d) and the pair of every choice
    pair_scores, pair_of_step = scores
    demos = likelihood.demonstrations
    if cluster == "trajectory":
        num_clusters = demos.num_trajectories
        owner = torch.arange(num_clusters)[:, None].expand_as(demos.states)[demos.mask]
    else:
        num_clusters = demos.total_steps
        owner = torch.arange(num_clusters)
    totals = torch.zeros(num_clusters, pair_scores.shape[1], dtype=pair_scores.dtype)
    totals.index_add_(0, owner, pair_scores[pair_of_step])
    meat = totals.T @ totals
    free = gaussian.free
    bread = gaussian.covariance[free][:, free]
    meat = meat[free][:, free]
    out = torch.zeros_like(gaussian.covariance)
    index = free.nonzero().squeeze(-1)
    out[index[:, None], index[None, :]] = bread @ meat @ bread if sandwich else torch.linalg.inv(meat)
    return (out + out.T) / 2, num_clusters


def _pair_scores(posterior: LogPosterior, space, theta: Tensor) -> tuple[Tensor, Tensor]:
    """``∂ log π(a|s)/∂θ`` of every distinct observed pair, and each choice's pair index."""
    likelihood = posterior.likelihood
    demos = likelihood.demonstrations
    A = likelihood.mdp.num_actions
    flat_pairs = demos.states[demos.mask] * A + demos.actions[demos.mask]
    distinct, pair_of_step = torch.unique(flat_pairs, return_inverse=True)
    theta = theta.detach().clone().requires_grad_(True)
    log_policy = likelihood.log_choice_probabilities(_reward(posterior, space, theta)).reshape(-1)
    rows = [
        torch.autograd.grad(log_policy[k], theta, retain_graph=i + 1 < distinct.numel())[0]
        for i, k in enumerate(distinct.tolist())
    ]
    return torch.stack(rows), pair_of_step
