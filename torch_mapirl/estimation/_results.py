r"""One fit, many covariances: the results of [`estimate`][torch_mapirl.estimate].

Like statsmodels' ``LikelihoodModelResults`` with ``get_robustcov_results``, the expensive parts
are computed once and every covariance is read from them: the Hessian ``H = −∇² log P(θ̂)`` (the
Laplace approximation's precision) when the results are made, the per-choice scores the first
time a score covariance is asked for. [`cov`][EstimationResults.cov] gives any covariance;
[`with_covariance`][EstimationResults.with_covariance] a view whose standard errors, intervals,
p-values, Wald tests and summary use another one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_fraction
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError, NotPositiveDefiniteError
from torch_mapirl.estimation._scores import ChoiceScores, choice_scores
from torch_mapirl.inference import LaplacePosterior, ParameterSpace
from torch_mapirl.likelihoods import ChoiceLikelihood

__all__ = ["EstimationResults", "WaldTest", "COVARIANCES", "CLUSTERS"]

#: The covariance kinds: inverse observed information, the sandwich, the outer product of scores.
COVARIANCES = ("observed", "robust", "opg")
# R Σ Rᵀ counts as singular below this fraction of its largest eigenvalue.
_RANK_RTOL = 1e-10
#: The clusters of a score covariance: each unit (a panel unit, all its pieces together; a
#: trajectory when the demonstrations name no units), each trajectory, or each choice alone.
CLUSTERS = ("unit", "trajectory", None)


@dataclass(frozen=True)
class WaldTest:
    """A Wald test of ``R θ = q``.

    Attributes:
        statistic: ``(Rθ̂ − q)ᵀ (R Σ Rᵀ)^{-1} (Rθ̂ − q)``.
        df: The number of restrictions (rows of ``R``).
        p_value: ``P(χ²_df > statistic)``.
        covariance_type: The covariance ``Σ`` the test used.
    """

    statistic: float
    df: int
    p_value: float
    covariance_type: str

    def __str__(self) -> str:
        """One line: the statistic, its degrees of freedom and p-value, and the covariance."""
        return f"Wald chi2({self.df}) = {self.statistic:.4f}, P > chi2 = {self.p_value:.4g} ({self.covariance_type})"


@dataclass(eq=False)
class _Fit:
    """What every covariance is read from, computed once (the scores and each covariance lazily)."""

    posterior: LogPosterior
    space: ParameterSpace
    gaussian: LaplacePosterior
    names: tuple[str, ...]
    log_likelihood: float
    covariances: dict = field(default_factory=dict)

    @functools.cached_property
    def scores(self) -> ChoiceScores:
        likelihood = self.posterior.likelihood
        if self.posterior.prior is not None:
            raise ArgumentError("covariance='robust' and 'opg' are maximum-likelihood covariances: use prior=None")
        if not isinstance(likelihood, ChoiceLikelihood):
            raise ArgumentError(
                "covariance='robust' and 'opg' need per-choice log-likelihood terms, which "
                f"{type(likelihood).__name__} does not have (BoltzmannLikelihood and SoftChoiceLikelihood do); "
                "use covariance='observed'"
            )
        return choice_scores(self.posterior, self.space, self.gaussian.mean)

    def covariance(self, kind: str, cluster: str | None) -> tuple[Tensor, int | None]:
        """``(d, d)`` covariance of ``kind`` and its number of clusters (``None`` for ``"observed"``), made once."""
        key = (kind, cluster if kind != "observed" else None)
        if key not in self.covariances:
            self.covariances[key] = self._covariance(kind, cluster)
        return self.covariances[key]

    def _covariance(self, kind: str, cluster: str | None) -> tuple[Tensor, int | None]:
        if kind == "observed":
            return self.gaussian.covariance, None
        totals = self.scores.cluster_totals(cluster)
        free = self.gaussian.free
        meat = (totals.T @ totals)[free][:, free]
        if kind == "robust":
            bread = self.gaussian.covariance[free][:, free]
            inner = bread @ meat @ bread
        else:
            inner = torch.linalg.inv(meat)
        out = torch.zeros_like(self.gaussian.covariance)
        index = free.nonzero().squeeze(-1)
        out[index[:, None], index[None, :]] = inner
        return (out + out.T) / 2, totals.shape[0]


class EstimationResults:
    """θ̂ with every covariance from one fit; standard errors, tests and tables of a chosen one.

    Made by [`estimate`][torch_mapirl.estimate]; ``print(results)`` shows the summary.

    Attributes:
        names: One name per coordinate of θ.
        theta: ``(d,)`` θ̂.
        log_likelihood: ``log L(θ̂)``, the likelihood term alone.
        num_observations: The number of observed choices (state-action pairs).
        likelihood: The likelihood's class name.
        certified: Whether θ̂ is a certified stationary point (always: ``laplace`` refuses others).
        kind: The covariance this view reports: ``"observed"``, ``"robust"`` or ``"opg"``.
        cluster: Its clusters for ``"robust"`` and ``"opg"``: ``"unit"``, ``"trajectory"`` or ``None``.
    """

    def __init__(self, fit: _Fit, kind: str = "observed", cluster: str | None = "unit") -> None:
        self.check_view(kind, cluster)
        self._fit, self.kind, self.cluster = fit, kind, cluster
        self.names, self.theta, self.log_likelihood = fit.names, fit.gaussian.mean, fit.log_likelihood
        likelihood = fit.posterior.likelihood
        self.num_observations = likelihood.demonstrations.total_steps
        self.likelihood, self.certified = type(likelihood).__name__, True
        if kind == "observed":  # the Laplace covariance: made only when asked for (d² numbers)
            self.num_clusters = None
        else:  # computed now: a refusal (a prior, no per-choice terms) shows at once
            self.num_clusters = fit.covariance(kind, cluster)[1]

    @staticmethod
    def check_view(kind, cluster) -> None:
        """Refuse an unknown covariance kind or cluster (before any work is done)."""
        if kind not in COVARIANCES:
            raise ArgumentError(f"covariance must be one of {COVARIANCES}; got {kind!r}")
        if cluster not in CLUSTERS:
            raise ArgumentError(f"cluster must be 'unit', 'trajectory' or None; got {cluster!r}")

    # ------------------------------------------------------------------ covariances
    def cov(self, kind: str | None = None, cluster: str | None = "unit") -> Tensor:
        """``(d, d)`` covariance of θ̂ of any kind, from the one fit (zero rows for coordinates on a box).

        Args:
            kind: ``"observed"`` (inverse observed information; the Laplace covariance under a
                prior), ``"robust"`` (sandwich ``H^{-1} B H^{-1}``) or ``"opg"`` (``B^{-1}``, BHHH);
                ``None``: this view's.
            cluster: For ``"robust"`` and ``"opg"``: ``"unit"`` (each panel unit, all its pieces
                together), ``"trajectory"`` or ``None`` (each choice alone).

        Raises:
            ArgumentError: An unknown kind or cluster, or a score covariance under a prior or for
                a likelihood without per-choice terms.
        """
        if kind is None:
            return self.covariance
        return self.with_covariance(kind, cluster).covariance

    def with_covariance(self, kind: str, cluster: str | None = "unit") -> EstimationResults:
        """The same fit reporting another covariance (no Hessian recomputed; scores computed once).

        Args:
            kind: ``"observed"``, ``"robust"`` or ``"opg"``.
            cluster: For ``"robust"`` and ``"opg"``: ``"unit"``, ``"trajectory"`` or ``None``.
        """
        return EstimationResults(self._fit, kind, cluster)

    @property
    def covariance(self) -> Tensor:
        """``(d, d)`` the covariance this view reports (zero rows for coordinates on a box)."""
        return self._fit.covariance(self.kind, self.cluster)[0]

    @property
    def covariance_type(self) -> str:
        """How the covariance of this view was computed, in words."""
        if self.kind == "observed":
            return "observed information" if self._fit.posterior.prior is None else "Laplace posterior"
        kind = "robust (sandwich" if self.kind == "robust" else "outer product of scores (BHHH"
        return kind + (f", clustered by {self.cluster})" if self.cluster else ")")

    # ------------------------------------------------------------------ inference
    @property
    def params(self) -> Tensor:
        """The statsmodels name of ``theta``: the same ``(d,)`` tensor."""
        return self.theta

    @property
    def bse(self) -> Tensor:
        """The statsmodels name of [`standard_errors`][]."""
        return self.standard_errors

    @functools.cached_property
    def standard_errors(self) -> Tensor:
        """``(d,)`` square roots of the covariance's diagonal (the observed kind's without the matrix)."""
        if self.kind == "observed":
            return self._fit.gaussian.marginal_std()  # linear in d for a low-rank Laplace precision
        return self.covariance.diagonal().clamp_min(0).sqrt()

    @property
    def z_values(self) -> Tensor:
        """``(d,)`` θ̂ / SE (NaN where the SE is 0)."""
        errors = self.standard_errors
        return torch.where(errors > 0, self.theta / errors, torch.full_like(errors, math.nan))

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
        return self.theta - spread, self.theta + spread

    def wald_test(self, restrictions, values=None) -> WaldTest:
        """The Wald test of the linear restrictions ``R θ = q`` with this view's covariance.

        Args:
            restrictions (Tensor | Sequence): ``R``, ``(r, d)`` (or ``(d,)`` for one restriction), finite.
            values (Tensor | Sequence | None): ``q``, ``(r,)`` (default zeros).

        Returns:
            The [`WaldTest`][].

        Raises:
            ArgumentError: ``R`` or ``q`` of the wrong shape or not finite.
            NotPositiveDefiniteError: ``R Σ Rᵀ`` is singular: the restrictions are dependent, or
                touch a coordinate held on the prior's box (its variance is 0).
        """
        d = self.theta.numel()
        matrix = torch.as_tensor(restrictions, dtype=self.theta.dtype)
        matrix = matrix.reshape(1, -1) if matrix.dim() == 1 else matrix
        if matrix.dim() != 2 or matrix.shape[1] != d or matrix.shape[0] < 1:
            raise ArgumentError(f"restrictions must be (r, {d}) or ({d},); got shape {tuple(matrix.shape)}")
        target = matrix.new_zeros(matrix.shape[0]) if values is None else torch.as_tensor(values, dtype=matrix.dtype)
        target = target.reshape(-1)
        if target.shape != (matrix.shape[0],):
            raise ArgumentError(
                f"values must hold {matrix.shape[0]} numbers, one per restriction; got {target.numel()}"
            )
        for name, tensor in (("restrictions", matrix), ("values", target)):
            bad = (~torch.isfinite(tensor)).nonzero()
            if bad.shape[0]:
                index = tuple(bad[0].tolist())
                raise ArgumentError(f"{name} must be finite; got {float(tensor[index])} at {index}")
        gap = matrix @ self.theta - target
        middle = matrix @ self.covariance @ matrix.T
        middle = (middle + middle.T) / 2
        spectrum = torch.linalg.eigvalsh(middle)
        # relative to its largest eigenvalue: rounding leaves a dependent R a tiny positive pivot
        if not float(spectrum[0]) > _RANK_RTOL * float(spectrum[-1].abs()):
            raise NotPositiveDefiniteError(
                f"R Σ Rᵀ is singular ({self.covariance_type}; eigenvalues {spectrum.tolist()}): the restrictions "
                "are linearly dependent or touch a coordinate held on the prior's box"
            )
        statistic = float(gap @ torch.linalg.solve(middle, gap))
        df = matrix.shape[0]
        p_value = float(torch.special.gammaincc(torch.tensor(df / 2, dtype=torch.float64), torch.tensor(statistic / 2)))
        return WaldTest(statistic, df, p_value, self.covariance_type)

    # ------------------------------------------------------------------ tables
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
        columns = (self.theta, self.standard_errors, self.z_values, self.p_values, lower, upper)
        for i, name in enumerate(self.names):
            e, s, z, p, lo, hi = (float(column[i]) for column in columns)
            lines.append(f"{name:<{width}}{e:>12.4f}{s:>11.3f}{z:>9.3f}{p:>9.3f}{lo:>12.3f}{hi:>11.3f}")
        lines.append(rule)
        return "\n".join(lines)

    def __str__(self) -> str:
        """[`summary`][] at 95%."""
        return self.summary()

    def __repr__(self) -> str:
        """The class, θ̂'s size and this view's covariance."""
        return f"EstimationResults(parameters={len(self.names)}, covariance={self.covariance_type!r})"
