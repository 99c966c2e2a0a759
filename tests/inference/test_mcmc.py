"""NUTS/HMC on Pyro: known answers, the chain against quadrature, seeds, files, bad inputs."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper.problems import build_posterior, make_problem
from tests.helpers import chain_quadrature_moments, random_mdp

pytest.importorskip("pyro")


def _flat_likelihood_posterior(generator, prior, features=3):
    """A posterior equal to its prior up to ~1e-12: the likelihood has β = 1e-12."""
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=features)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(features, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=3, horizon=5, generator=generator)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=1e-12)
    return mdp, mi.LogPosterior(mi.LinearReward(mdp.features), prior, likelihood)


def _sample(posterior, seed=0, **options):
    draws = options.pop("num_samples", 300)
    # warn=False: these tests run short chains for the mechanics; tests/inference/test_diagnostics.py
    # checks the warnings themselves
    settings = {"warmup_steps": 150, "num_chains": 2, "progress": False, "warn": False} | options
    return mi.sample_posterior(posterior, draws, generator=torch.Generator().manual_seed(seed), **settings)


@pytest.mark.slow
def test_gaussian_answer_within_monte_carlo_error(generator):
    loc, scale = 0.3, 0.5
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=loc, scale=scale))
    samples = _sample(posterior)
    assert samples.samples.shape == (2, 300, 3)
    error = 4 * scale / samples.ess("mean").sqrt()
    assert bool(((samples.mean - loc).abs() <= error).all()), (samples.mean, error)
    covariance = torch.cov(samples.samples.reshape(-1, 3).T)
    torch.testing.assert_close(covariance, scale**2 * torch.eye(3), atol=0.35 * scale**2, rtol=0)


@pytest.mark.slow
def test_box_prior_through_the_bijection_is_uniform(generator):
    # uniform on [-1, 2]: mean 0.5, variance 9/12, only right with the sigmoid's log-Jacobian
    _, posterior = _flat_likelihood_posterior(generator, mi.UniformPrior(-1.0, 2.0), features=2)
    samples = _sample(posterior, num_samples=500)
    assert bool((samples.samples >= -1).all() and (samples.samples <= 2).all())
    assert bool(((samples.mean - 0.5).abs() <= 4 * 0.866 / samples.ess("mean").sqrt()).all()), samples.mean
    torch.testing.assert_close(samples.std**2, torch.full((2,), 0.75), atol=0.2, rtol=0)


def _batch_means_error(draws: torch.Tensor, batches: int = 10) -> torch.Tensor:
    """Standard error of the mean from batch means within each chain."""
    chains, n, d = draws.shape
    means = draws[:, : n // batches * batches].reshape(chains * batches, n // batches, d).mean(1)
    return means.std(0) / means.shape[0] ** 0.5


@pytest.mark.slow
def test_chain_mean_matches_quadrature_within_four_batch_means_errors():
    exact, _ = chain_quadrature_moments()
    posterior = build_posterior(make_problem("chain"), "boltzmann", "gaussian", beta=1.1)
    samples = _sample(posterior, num_samples=400)
    error = _batch_means_error(samples.samples)
    assert bool(((samples.mean - exact).abs() <= 4 * error).all()), (samples.mean, exact, error)
    assert float(samples.rhat().max()) < 1.05


def test_same_seed_same_draws_and_global_rng_untouched(generator):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    state = torch.random.get_rng_state()
    first = _sample(posterior, seed=5, num_samples=40, warmup_steps=30)
    assert torch.equal(torch.random.get_rng_state(), state)
    again = _sample(posterior, seed=5, num_samples=40, warmup_steps=30)
    other = _sample(posterior, seed=6, num_samples=40, warmup_steps=30)
    assert torch.equal(first.samples, again.samples)
    assert not torch.equal(first.samples, other.samples)


@pytest.mark.slow
def test_hmc_kernel_and_summary(generator):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    samples = _sample(posterior, kernel=mi.inference.HMC(num_steps=5), num_samples=100, warmup_steps=50)
    summary = samples.overview()
    assert samples.kernel == "hmc" and summary["chains"] == 2 and summary["draws"] == 100
    assert 0 < summary["acceptance"] <= 1 and summary["potential_calls"] > 0
    assert {"ess_min", "rhat_max", "seconds_per_effective_sample", "cache_hit_rate"} <= set(summary)


@pytest.mark.parametrize("kernel", ["nuts", "hmc"])
def test_the_runner_steps_pyros_kernels_to_the_draws_of_pyros_own_mcmc(generator, kernel):
    # the one loop against Pyro's MCMC on the same potential, start and seed: the same draws
    from pyro.infer.mcmc import HMC, MCMC, NUTS

    from torch_mapirl.inference._mcmc import whitened_potential
    from torch_mapirl.inference._potential import parameter_space

    _, posterior = _flat_likelihood_posterior(generator, mi.UniformPrior(-1.0, 1.0), features=2)
    ours = mi.inference.NUTS(max_tree_depth=6) if kernel == "nuts" else mi.inference.HMC(num_steps=4)
    samples = _sample(posterior, seed=2, num_samples=25, warmup_steps=15, kernel=ours, num_chains=1)
    space = parameter_space(posterior)
    potential = whitened_potential(posterior, space, posterior.theta().detach())
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(samples.seed)
        z0 = torch.randn(space.dimension, dtype=space.dtype)
        pyro_kernel = NUTS(potential_fn=potential, max_tree_depth=6) if kernel == "nuts" else None
        pyro_kernel = pyro_kernel or HMC(potential_fn=potential, num_steps=4)
        mcmc = MCMC(pyro_kernel, num_samples=25, warmup_steps=15, initial_params={"z": z0}, disable_progbar=True)
        mcmc.run()
    with torch.no_grad():
        theirs = potential.theta_of_u(potential.u_of_z(mcmc.get_samples()["z"].to(space.dtype)))
    assert torch.equal(samples.samples[0], theirs)
    assert samples.acceptance[0] == pytest.approx(mcmc.diagnostics()["acceptance rate"]["chain 0"])


def test_a_progress_bar_per_chain_on_request(generator, capsys):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    _sample(posterior, num_samples=5, warmup_steps=5, progress=True)
    err = capsys.readouterr().err
    assert "chain 1/2 sampling" in err and "chain 2/2 sampling" in err and "10/10" in err


def test_save_load_round_trip_and_foreign_files(generator, tmp_path):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    samples = _sample(posterior, num_samples=20, warmup_steps=10)
    path = tmp_path / "draws.pt"
    samples.save(path)
    loaded = mi.PosteriorSamples.load(path)
    assert torch.equal(loaded.samples, samples.samples) and loaded.cache == samples.cache
    assert loaded.extra == samples.extra and loaded.seed == samples.seed
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(mi.errors.MapIRLError, match="junk.pt"):
        mi.PosteriorSamples.load(tmp_path / "junk.pt")


def test_action_probabilities_count_each_draws_optimal_actions(generator):
    mdp, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    samples = _sample(posterior, num_samples=30, warmup_steps=20)
    probabilities = samples.action_probabilities(mdp)
    expected = torch.zeros(6, 3)
    for theta in samples.samples.reshape(-1, 2):
        expected += mi.mdp.near_best(mi.mdp.policy_iteration(mdp, mdp.linear_reward(theta)).q).double()
    torch.testing.assert_close(probabilities, expected / 60)
    assert bool((probabilities.sum(-1) >= 1 - 1e-12).all())


def test_bad_inputs_are_named(generator):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    with pytest.raises(mi.errors.ArgumentError, match="num_samples must be an int >= 1; got 0"):
        mi.sample_posterior(posterior, 0, warmup_steps=10)
    refusal = r"kernel must be a Kernel \(NUTS, HMC, EllipticalSlice, PolicyWalk\) or None; got object"
    with pytest.raises(mi.errors.ArgumentError, match=refusal):
        mi.sample_posterior(posterior, 10, warmup_steps=10, kernel=object())
    # a kernel's name, as the earlier API took it, is refused with the object to write instead
    with pytest.raises(mi.errors.ArgumentError, match=r"EllipticalSlice\(\); got the string 'elliptical'"):
        mi.sample_posterior(posterior, 10, warmup_steps=10, kernel="elliptical")
    flat = mi.LogPosterior(posterior.reward_model, None, posterior.likelihood)
    with pytest.raises(mi.errors.ArgumentError, match="needs a proper prior"):
        mi.sample_posterior(flat, 10, warmup_steps=10)
    # (a likelihood that turns NaN is refused by the likelihood itself; poison the prior here, in
    # a subclass whose forward autograd differentiates: the closed form is the library's own prior's)
    calls = {"n": 0}

    class PoisonedPrior(mi.GaussianPrior):
        def forward(self, theta, **options):
            calls["n"] += 1
            value = super().forward(theta, **options)
            return value * float("nan") if calls["n"] > 40 else value

    posterior = mi.LogPosterior(posterior.reward_model, PoisonedPrior(loc=0.0, scale=1.0), posterior.likelihood)
    with pytest.raises(mi.errors.NonFiniteError, match="the log posterior is nan at potential call"):
        _sample(posterior, num_samples=20, warmup_steps=10, kernel=mi.inference.NUTS(whiten=False))


def test_mcmc_logger_writes_step_sizes_and_diagnostics(generator, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from torch_mapirl.inference import MCMCLogger

    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    _sample(posterior, num_samples=20, warmup_steps=10, callback=MCMCLogger(tmp_path, every=5))
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"mcmc/step_size/chain0", "mcmc/step_size/chain1", "mcmc/ess_min", "mcmc/rhat_max"} <= tags
    assert {"mcmc/acceptance", "mcmc/divergences", "solver/cache_hit_rate"} <= tags


def test_chains_in_worker_processes_give_the_same_draws(generator):
    _, posterior = _flat_likelihood_posterior(generator, mi.GaussianPrior(loc=0.0, scale=1.0), features=2)
    here = _sample(posterior, seed=9, num_samples=15, warmup_steps=10)
    workers = _sample(posterior, seed=9, num_samples=15, warmup_steps=10, processes=2)
    assert torch.equal(here.samples, workers.samples)
    assert workers.potential_calls == here.potential_calls
