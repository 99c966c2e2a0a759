r"""Point estimates with standard errors, the way an estimation package reports them.

Under a flat prior (``LogPosterior(model, None, likelihood)``) [`fit_map`][torch_mapirl.fit_map] is
maximum likelihood, and the [`EstimationResults`][torch_mapirl.estimation.EstimationResults] of
[`estimate`][] hold the fit's Hessian and (when first asked for) its per-choice scores, from which
they read each covariance:

* ``covariance="observed"``: the inverse observed information ``(−∇² log L(θ̂))^{-1}``, the
  Laplace covariance at the MLE. It is the asymptotic covariance when the model is right.
* ``covariance="robust"``: the sandwich ``H^{-1} B H^{-1}`` with ``H = −∇² log L(θ̂)`` and
  ``B = Σ_c s_c s_cᵀ``, ``s_c`` the score of cluster ``c`` — by default each unit of a panel (all
  the pieces a gap split it into; each trajectory when no units are named), whose choices may be
  correlated; ``cluster="trajectory"`` clusters the pieces, ``cluster=None`` every choice alone. It
  stays valid when the choice model is misspecified (White 1982).
* ``covariance="opg"``: ``B^{-1}``, the outer product of the scores (BHHH), what Rust (1987)
  reports; it equals the other two asymptotically when the model is right.

One call serves all three (``results.cov("robust")``, ``results.with_covariance("opg")``). With a
proper prior the same numbers are the Laplace posterior's mean and standard deviations.
Either way the transitions are taken as known: in a two-stage estimate (transitions first,
[`estimate_transitions`][torch_mapirl.estimation.estimate_transitions]) the errors ignore the first stage's noise.
"""

from __future__ import annotations

import torch

from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError
from torch_mapirl.estimation._results import EstimationResults, _Fit
from torch_mapirl.estimation._scores import reward_at
from torch_mapirl.fitting import MAPResult
from torch_mapirl.inference import laplace, parameter_space

__all__ = ["estimate"]


def estimate(
    posterior: LogPosterior,
    result: MAPResult | None = None,
    *,
    covariance: str = "observed",
    cluster: str | None = "unit",
    names=None,
) -> EstimationResults:
    r"""θ̂ with standard errors: the MLE under a flat prior, the Laplace posterior under a prior.

    Args:
        posterior: The posterior (``prior=None`` for maximum likelihood); its likelihood must sum
            over the data (``aggregate="sum"``).
        result: Its [`MAPResult`][torch_mapirl.MAPResult]; [`fit_map`][torch_mapirl.fit_map] runs when omitted.
        covariance: The covariance the results report first: ``"observed"`` (inverse observed
            information), ``"robust"`` (sandwich) or ``"opg"`` (inverse outer product of the
            scores, BHHH); the last two under a flat prior only, for a likelihood with
            ``log_choice_probabilities``. Any other is one ``results.cov(kind)`` away.
        cluster: For ``"robust"`` and ``"opg"``: ``"unit"`` (each panel unit one cluster, all the
            pieces a gap split it into together; each trajectory when the demonstrations name no
            units), ``"trajectory"`` (each piece) or ``None`` (each choice alone).
        names (Sequence[str] | None): One name per coordinate of θ (default: the parameter names with indices).

    Returns:
        The [`EstimationResults`][torch_mapirl.estimation.EstimationResults].

    Raises:
        ArgumentError: An unknown option, a likelihood that averages (``aggregate="mean"``), names
            of the wrong number, a robust covariance under a prior or for a likelihood without
            per-choice terms, or a result [`laplace`][torch_mapirl.laplace] refuses (not certified,
            no maximum, another posterior).
        NotPositiveDefiniteError: ``−∇² log L`` is singular at θ̂ (a coordinate the data do not identify).
    """
    EstimationResults.check_view(covariance, cluster)
    likelihood = posterior.likelihood if isinstance(posterior, LogPosterior) else None
    if likelihood is not None and getattr(likelihood, "aggregate", "sum") != "sum":
        raise ArgumentError(
            "standard errors need the log-likelihood of all the data: build the likelihood with aggregate='sum' "
            f"(this one has aggregate={likelihood.aggregate!r}, which divides its curvature by the data's size)"
        )
    space = parameter_space(posterior)
    labels = _names(names, space)
    gaussian = laplace(posterior, result)
    with torch.no_grad():
        log_likelihood = float(likelihood(reward_at(posterior, space, gaussian.mean)))
    return EstimationResults(_Fit(posterior, space, gaussian, labels, log_likelihood), covariance, cluster)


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
