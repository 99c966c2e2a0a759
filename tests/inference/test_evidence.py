"""The evidence by bridge sampling: against normalizers known in closed form and against quadrature."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.inference import Evidence, log_evidence
from torch_mapirl.inference._evidence import bridge_log_normalizer

SCALES = torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64)


def _student_t_errors(seeds: int, chains: int, draws: int, phi: float = 0.0) -> tuple[list[float], list[float]]:
    """Errors and standard errors of ``log Z`` for a Student-t (ν = 5) target times e^{3.7}.

    With ``phi > 0`` the draws are autocorrelated: a Gaussian-copula AR(1) per coordinate, its
    marginal the target's (each uniform transformed through the t's inverse CDF).
    """
    target = torch.distributions.StudentT(5.0, torch.zeros(3, dtype=torch.float64), SCALES)
    errors, standard_errors = [], []
    for seed in range(seeds):
        generator = torch.Generator().manual_seed(seed)
        noise = torch.randn(chains, draws, 3, generator=generator, dtype=torch.float64)
        normal = torch.empty_like(noise)
        normal[:, 0] = noise[:, 0]
        for t in range(1, draws):
            normal[:, t] = phi * normal[:, t - 1] + math.sqrt(1 - phi * phi) * noise[:, t]
        uniform = torch.distributions.Normal(0.0, 1.0).cdf(normal).clamp(1e-12, 1 - 1e-12)
        samples = SCALES * _t_quantile(uniform, 5.0)
        half = draws // 2
        evidence = bridge_log_normalizer(
            lambda u: float(target.log_prob(u).sum()) + 3.7,
            samples[:, :half],
            samples[:, half:],
            generator=generator,
        )
        errors.append(evidence.log_evidence - 3.7)
        standard_errors.append(evidence.standard_error)
    return errors, standard_errors


def _t_quantile(u: torch.Tensor, nu: float) -> torch.Tensor:
    """Student-t quantiles by bisection on its CDF (regularized incomplete beta)."""
    from scipy import stats

    return torch.as_tensor(stats.t.ppf(u.numpy(), nu), dtype=torch.float64)


@pytest.mark.parametrize("phi", [0.0, 0.8])
def test_the_bridge_finds_a_known_normalizer_within_its_stated_error(phi):
    errors, standard_errors = _student_t_errors(seeds=12, chains=4, draws=400, phi=phi)
    assert all(abs(e) <= 4 * s for e, s in zip(errors, standard_errors, strict=True)), (errors, standard_errors)
    rms = math.sqrt(sum(e * e for e in errors) / len(errors))
    mean_se = sum(standard_errors) / len(standard_errors)
    # the reported error is the spread over seeds (its own estimate varies; a factor of 2 either way)
    assert 0.5 * mean_se <= rms <= 2.0 * mean_se, (rms, mean_se)


def test_autocorrelated_draws_report_a_larger_error_than_independent_ones():
    _, independent = _student_t_errors(seeds=4, chains=4, draws=400, phi=0.0)
    _, correlated = _student_t_errors(seeds=4, chains=4, draws=400, phi=0.9)
    assert sum(correlated) > 1.5 * sum(independent), (correlated, independent)


def _chain_posterior(prior: mi.priors.Prior) -> mi.LogPosterior:
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)
    return mi.LogPosterior(mi.LinearReward(mdp), prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.1))


def _quadrature_log_evidence(posterior: mi.LogPosterior, low: float, high: float, points: int) -> float:
    """``log ∫∫ P(X | θ) P(θ) dθ`` over the box by the trapezoid rule."""
    grid = torch.linspace(low, high, points, dtype=torch.float64)
    r1, r5 = torch.meshgrid(grid, grid, indexing="ij")
    weights = torch.stack([r1.reshape(-1), r5.reshape(-1)], dim=-1)
    mdp = posterior.likelihood.mdp
    with torch.no_grad():
        log_likelihood = posterior.likelihood(mdp.linear_reward(weights))
        log_prior = posterior.prior(weights, event_dim=1)
    edge = torch.ones(points, dtype=torch.float64)
    edge[0] = edge[-1] = 0.5
    cell = ((high - low) / (points - 1)) ** 2
    log_weights = (log_likelihood + log_prior).reshape(points, points) + (edge[:, None] * edge[None, :] * cell).log()
    return float(torch.logsumexp(log_weights.reshape(-1), 0))


@pytest.mark.filterwarnings("ignore::torch_mapirl.errors.SamplerWarning")  # short chains, on purpose
@pytest.mark.parametrize(
    "prior", [mi.UniformPrior(0.0, 1.0), mi.GaussianPrior(0.3, 0.4, 0.0, 1.0)], ids=["uniform", "gaussian"]
)
def test_the_chains_evidence_matches_quadrature(prior):
    posterior = _chain_posterior(prior)
    samples = mi.sample_posterior(
        posterior,
        300,
        warmup_steps=150,
        num_chains=2,
        generator=0,
        kernel=mi.inference.EllipticalSlice(start="prior"),
        progress=False,
    )
    evidence = log_evidence(posterior, samples, generator=torch.Generator().manual_seed(1))
    reference = _quadrature_log_evidence(posterior, 0.0, 1.0, 101)
    assert evidence.standard_error < 0.05
    assert abs(evidence.log_evidence - reference) <= 4 * evidence.standard_error, (evidence, reference)
    assert evidence.posterior_draws == 2 * 150 and evidence.proposal_draws == 300


def test_a_log_bayes_factor_carries_both_errors():
    a = Evidence(-3.0, 0.03, 0.0009, 5, 100, 80.0, 100)
    b = Evidence(-5.0, 0.04, 0.0016, 6, 100, 70.0, 100)
    value, error = a.log_bayes_factor(b)
    assert value == pytest.approx(2.0) and error == pytest.approx(0.05)
    with pytest.raises(mi.errors.ArgumentError, match="other must be an Evidence; got float"):
        a.log_bayes_factor(1.0)


def _samples(draws: torch.Tensor) -> mi.inference.PosteriorSamples:
    chains = draws.shape[0]
    zeros = torch.zeros(chains)
    return mi.inference.PosteriorSamples(draws, "elliptical", zeros + 1, zeros, zeros * float("nan"), 0.0)


def test_the_evidence_refuses_what_it_cannot_estimate():
    posterior = _chain_posterior(mi.UniformPrior(0.0, 1.0))
    inside = torch.rand(2, 20, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 0.8 + 0.1
    flat = mi.LogPosterior(posterior.reward_model, None, posterior.likelihood)
    with pytest.raises(mi.errors.ArgumentError, match="needs a proper prior"):
        log_evidence(flat, _samples(inside))
    with pytest.raises(mi.errors.ArgumentError, match=r"draws of shape \(2, 20, 3\); the posterior's θ has 2"):
        log_evidence(posterior, _samples(torch.rand(2, 20, 3, dtype=torch.float64)))
    with pytest.raises(mi.errors.ArgumentError, match="7 draws per chain; the evidence needs at least 8"):
        log_evidence(posterior, _samples(inside[:, :7]))
    on_edge = inside.clone()
    on_edge[1, 4, 0] = 1.0
    with pytest.raises(mi.errors.ArgumentError, match=r"samples.samples\[1, 4, 0\] = 1.0 lies on the prior's box"):
        log_evidence(posterior, _samples(on_edge))
    with pytest.raises(mi.errors.ArgumentError, match="samples must be PosteriorSamples; got Tensor"):
        log_evidence(posterior, inside)
    nan = inside.clone()
    nan[0, 3, 1] = float("nan")
    with pytest.raises(mi.errors.ArgumentError, match=r"\[0, 3, 1\] is nan"):
        log_evidence(posterior, _samples(nan))
