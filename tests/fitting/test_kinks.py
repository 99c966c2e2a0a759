"""The MAP is the MAP: certified stationarity, steps off ties and kinks, and invariances of the fit.

The log posterior is piecewise smooth (``Q*`` is piecewise linear in the reward), so a fit can
stall on a tie (θ = 0 ties every action) or a kink. These tests renumber actions and states,
rescale features with the prior, switch cache modes, and compare with brute force, on seeded
random MDPs (dense and CSR): every way of writing the same problem down must reach the same
log posterior.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

import torch_mapirl as mi
from tests.helpers import random_transitions
from torch_mapirl._reading import with_checksum
from torch_mapirl.fitting._hull import min_norm_element
from torch_mapirl.fitting._kinks import certify

LIKELIHOODS = {
    "boltzmann": lambda mdp, demos, **kw: mi.BoltzmannLikelihood(mdp, demos, beta=5.0, **kw),
    "value": lambda mdp, demos, **kw: mi.ValueLikelihood(mdp, demos, beta=5.0, **kw),
    "policy_matching": lambda mdp, demos, **kw: mi.PolicyMatchingLikelihood(mdp, demos, beta=20.0, **kw),
    "game": lambda mdp, demos, **kw: mi.GameLikelihood(mdp, demos, beta=5.0, **kw),
}


def _problem(seed, *, states=10, actions=4, features=3, sparse=False):
    """A random MDP with features, a true weight and its expert's demonstrations (transitions dense)."""
    generator = torch.Generator().manual_seed(seed)
    transitions = random_transitions(states, actions, generator, density=0.5)
    initial = torch.rand(states, generator=generator)
    phi = torch.rand(states, features, generator=generator)
    weight = torch.randn(features, generator=generator)
    mdp = mi.TabularMDP(transitions, 0.9, initial / initial.sum(), phi)
    policy = mi.mdp.policy_iteration(mdp, phi @ weight).policy
    demos = mi.Demonstrations.sample(mdp, policy, 8, 15, generator)
    return transitions, initial / initial.sum(), phi, demos, sparse


def _posterior(parts, *, likelihood="boltzmann", prior=None, cache_mode="cached", scale=1.0, weight=None):
    transitions, initial, phi, demos, sparse = parts
    t = transitions.to_sparse() if sparse else transitions  # COO in, CSR inside
    mdp = mi.TabularMDP(t, 0.9, initial, phi * scale)
    prior = mi.GaussianPrior(0.0, 0.5 / scale) if prior is None else prior
    model = mi.LinearReward(mdp) if weight is None else mi.LinearReward(mdp, weight)
    return mi.LogPosterior(model, prior, LIKELIHOODS[likelihood](mdp, demos, cache_mode=cache_mode))


def _permute_actions(parts, permutation):
    transitions, initial, phi, demos, sparse = parts
    permutation = torch.tensor(permutation)
    inverse = torch.argsort(permutation)
    demos = mi.Demonstrations(demos.states, permutation[demos.actions])
    return transitions[:, inverse], initial, phi, demos, sparse


def _permute_states(parts, permutation):
    transitions, initial, phi, demos, sparse = parts
    permutation = torch.tensor(permutation)  # new index of old state s is permutation[s]
    inverse = torch.argsort(permutation)
    moved = transitions[inverse][:, :, inverse]
    demos = mi.Demonstrations(permutation[demos.states], demos.actions)
    return moved, initial[inverse], phi[inverse], demos, sparse


def _fit(posterior, **options):
    result = mi.fit_map(posterior, **options)
    assert result.status.converged, result.status
    assert result.certified
    return result


def _close(a, b, rtol=1e-8):
    return abs(a - b) <= rtol * max(1.0, abs(a), abs(b))


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_action_renumbering_reaches_the_same_map(seed, sparse):
    parts = _problem(seed, sparse=sparse)
    reference = _fit(_posterior(parts))
    for permutation in ([2, 0, 3, 1], [3, 2, 1, 0]):
        renumbered = _fit(_posterior(_permute_actions(parts, permutation)))
        assert _close(renumbered.log_posterior, reference.log_posterior), (renumbered, reference)
        torch.testing.assert_close(renumbered.weight, reference.weight, atol=1e-3, rtol=0)


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("seed", [3, 4])
def test_state_renumbering_reaches_the_same_map(seed, sparse):
    parts = _problem(seed, sparse=sparse)
    reference = _fit(_posterior(parts))
    permutation = torch.randperm(10, generator=torch.Generator().manual_seed(seed)).tolist()
    renumbered = _fit(_posterior(_permute_states(parts, permutation)))
    assert _close(renumbered.log_posterior, reference.log_posterior)


@pytest.mark.parametrize("seed", [5, 6])
def test_features_rescaled_with_the_prior_reach_the_same_map(seed):
    parts = _problem(seed)
    box = dict(low=-2.0, high=2.0)
    reference = _fit(_posterior(parts, prior=mi.GaussianPrior(0.0, 0.5, **box)))
    scaled = _fit(_posterior(parts, scale=10.0, prior=mi.GaussianPrior(0.0, 0.05, low=-0.2, high=0.2)))
    # w' = w/10 has 10× the density: the log posterior shifts by d·log 10 (d = 3)
    assert _close(scaled.log_posterior - 3 * math.log(10.0), reference.log_posterior)
    torch.testing.assert_close(scaled.weight * 10.0, reference.weight, atol=1e-3, rtol=0)


@pytest.mark.parametrize("seed", range(7, 13))
def test_cache_modes_reach_the_same_map(seed):
    parts = _problem(seed, sparse=seed % 2 == 0)
    values = [_fit(_posterior(parts, cache_mode=mode)).log_posterior for mode in ("cached", "warm", "cold")]
    assert all(_close(v, values[0]) for v in values), values


def test_the_all_tied_start_is_left_when_a_better_point_exists():
    """θ = 0 ties every action; the plain rules returned it after one step as converged."""
    parts = _problem(0)
    for permutation in itertools.islice(itertools.permutations(range(4)), 0, 24, 5):
        posterior = _posterior(_permute_actions(parts, list(permutation)))
        with torch.no_grad():
            start = float(posterior())
        result = mi.fit_map(posterior)
        assert result.log_posterior > start + 1.0
        assert bool(result.weight.abs().max() > 0)


def _renumbered_gridworld(permutation):
    """The issue's case: a 6×6 gridworld (dense, 4 block features), Gaussian prior, β = 5, actions renumbered."""
    from torch_mapirl import envs

    base = envs.gridworld_mdp(size=6, block=3, sparse=False)
    phi = base.features.to_dense()
    weight = torch.randn(4, generator=torch.Generator().manual_seed(0))
    policy = mi.mdp.policy_iteration(base, phi @ weight).policy
    demos = mi.Demonstrations.sample(base, policy, 10, 20, torch.Generator().manual_seed(1))
    permutation = torch.tensor(permutation)
    transitions = base.dense_transitions()[:, torch.argsort(permutation)]
    demos = mi.Demonstrations(demos.states, permutation[demos.actions])
    mdp = mi.TabularMDP(transitions, base.discount, base.initial, features=phi)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=5.0)
    return mi.LogPosterior(mi.LinearReward(mdp.features), mi.GaussianPrior(0.0, 0.5), likelihood)


def test_renumbered_gridworld_stalls_under_the_plain_rules_and_not_with_the_certificate():
    reference = _fit(_renumbered_gridworld([0, 1, 2, 3]))
    plain = mi.fit_map(_renumbered_gridworld([2, 0, 3, 1]), certify=False)
    assert plain.steps == 1 and not bool(plain.weight.any())  # the defect: the start, "converged"
    assert plain.log_posterior < reference.log_posterior - 10.0
    for permutation in ([2, 0, 3, 1], [1, 2, 3, 0], [3, 2, 1, 0]):
        renumbered = _fit(_renumbered_gridworld(permutation))
        assert _close(renumbered.log_posterior, reference.log_posterior)


def _brute_force(posterior, low, high, dimension, grid=9):
    """The best point of a grid polished by Nelder–Mead (derivative-free), as a log posterior."""
    weight = posterior.reward_model.weight

    def negative(x):
        with torch.no_grad():
            weight.copy_(torch.as_tensor(np.clip(x, low, high)))
            value = float(posterior())
        return -value if math.isfinite(value) else math.inf

    axes = [np.linspace(low, high, grid)] * dimension
    points = sorted(itertools.product(*axes), key=negative)[:3]
    best = math.inf
    for point in points:
        polished = minimize(negative, np.array(point), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
        best = min(best, polished.fun)
    return -best


@pytest.mark.parametrize("likelihood", sorted(LIKELIHOODS))
@pytest.mark.parametrize("boxed", [False, True])
def test_map_matches_brute_force_in_low_dimension(likelihood, boxed):
    parts = _problem(21, states=8, actions=3, features=2)
    prior = mi.GaussianPrior(0.0, 0.5, low=-0.6, high=0.6) if boxed else mi.GaussianPrior(0.0, 0.5)
    fitted = mi.fit_map(_posterior(parts, likelihood=likelihood, prior=prior), max_steps=300)
    assert fitted.status.converged and fitted.certified
    low, high = (-0.6, 0.6) if boxed else (-2.0, 2.0)
    brute = _brute_force(_posterior(parts, likelihood=likelihood, prior=prior), low, high, 2)
    # the fit is never below brute force (beyond 1e-8), and brute force finds nothing higher
    assert fitted.log_posterior >= brute - 1e-8 * max(1.0, abs(brute)), (fitted.log_posterior, brute)


def test_certificate_finds_ascent_at_a_convex_kink_and_certifies_a_concave_one():
    """At 0, −|x₁| + |x₂| rises along x₂ (not stationary) and −|x₁| − |x₂| is maximal."""

    def make(sign):
        def value_and_gradient(theta):
            value = -abs(float(theta[0])) + sign * abs(float(theta[1]))
            gradient = torch.stack([-torch.sign(theta[0]), sign * torch.sign(theta[1])])
            return value, gradient

        return value_and_gradient

    origin = torch.zeros(2)
    tie_break = torch.tensor([-1.0, -1.0])  # a subgradient, as a solver's tie-break picks one
    rising = certify(make(+1.0), origin, 0.0, tie_break, rtol=1e-9)
    assert not rising.stationarity.certified and rising.log_posterior > 0.0
    peak = certify(make(-1.0), origin, 0.0, tie_break, rtol=1e-9)
    assert peak.stationarity.certified and peak.theta is None
    assert peak.stationarity.kinked and peak.stationarity.hull_norm < 1e-6


def test_certificate_respects_the_box():
    """At a corner of the box with the gradient pointing out, nothing feasible rises."""

    def value_and_gradient(theta):
        return float(theta.sum()), torch.ones(2)

    corner = torch.ones(2)
    probe = certify(value_and_gradient, corner, 2.0, torch.ones(2), rtol=1e-9, bounds=(-torch.ones(2), torch.ones(2)))
    assert probe.stationarity.certified and probe.stationarity.gradient_norm == 0.0


def test_min_norm_element_of_a_hull():
    rows = torch.tensor([[1.0, 1.0], [-1.0, 1.0], [0.0, 3.0]])
    torch.testing.assert_close(min_norm_element(rows), torch.tensor([0.0, 1.0]), atol=1e-7, rtol=0)
    torch.testing.assert_close(min_norm_element(rows[:1]), rows[0])


def test_result_states_its_measure_for_every_stop():
    parts = _problem(0)
    stopped = mi.fit_map(_posterior(parts), max_steps=1)
    assert stopped.status == mi.MAPStatus.MAX_STEPS and stopped.stationarity is not None
    assert not stopped.certified and stopped.stationarity.largest_gain > 0
    converged = mi.fit_map(_posterior(parts))
    assert converged.certified and converged.stationarity.largest_gain <= converged.stationarity.tolerance
    assert "largest directional derivative" in converged.stationarity.describe()


def test_without_rtol_a_fit_at_a_kink_reaches_the_map_and_says_it_stalled():
    """With rtol disabled, gtol cannot be met at a maximum on a kink: the fit stalls there, and says so."""
    parts = _problem(0)
    reference = _fit(_posterior(parts))
    with pytest.warns(
        mi.errors.ConvergenceWarning, match="stalled at step .* gtol=1e-09 is not met .*sampled-hull norm"
    ):
        result = mi.fit_map(_posterior(parts), rtol=None, gtol=1e-9, max_steps=200)
    assert result.status == mi.MAPStatus.STALLED and not result.status.converged
    assert _close(result.log_posterior, reference.log_posterior)
    assert result.stationarity.kinked and result.stationarity.hull_norm > 1e-9


def _boxed_posterior(parts, seed_shift=0.0):
    prior = mi.GaussianPrior(0.0, 0.5, low=-1.0, high=1.0)
    return _posterior(parts, prior=prior)


def test_laplace_refuses_a_result_that_is_not_certified():
    parts = _problem(0)
    posterior = _posterior(parts)
    start = mi.fit_map(posterior, max_steps=0)
    assert not start.certified
    with pytest.raises(mi.errors.ArgumentError, match="not certified stationary .*status max_steps.*largest gain"):
        mi.laplace(posterior, start)
    plain = mi.fit_map(_posterior(parts), certify=False)
    with pytest.raises(mi.errors.ArgumentError, match="no stationarity measure"):
        mi.laplace(_posterior(parts), plain)


def test_laplace_refuses_a_mode_outside_the_box_and_one_of_another_posterior():
    import dataclasses

    parts = _problem(1)
    posterior = _boxed_posterior(parts)
    result = _fit(posterior)
    outside = result.weight.clone()
    outside[1] = 1.5
    with pytest.raises(
        mi.errors.ArgumentError, match=r"result.weight\[1\] = 1.5 lies outside the prior's box \[-1.0, 1.0\]"
    ):
        mi.laplace(posterior, dataclasses.replace(result, weight=outside))
    other = _boxed_posterior(_problem(2))  # same size, other MDP and data
    with pytest.raises(mi.errors.ArgumentError, match="belongs to another posterior"):
        mi.laplace(other, result)
    assert mi.laplace(posterior, result).mean.shape == (3,)


def test_restarts_keep_a_certified_fit_over_a_higher_uncertified_one():
    parts = _problem(0)
    result = mi.fit_map(_posterior(parts), restarts=3, generator=torch.Generator().manual_seed(0))
    assert result.certified and all(r.stationarity is not None for r in result.restarts)
    short = mi.fit_map(_posterior(parts), restarts=2, generator=torch.Generator().manual_seed(0), max_steps=1)
    assert len(short.restarts) == 2  # none certified within one step: the highest is kept
    assert short.log_posterior == max(r.log_posterior for r in short.restarts)


def test_a_converged_checkpoint_whose_point_is_not_certified_goes_on(tmp_path):
    parts = _problem(0)
    path = tmp_path / "fit.pt"
    first = _fit(_posterior(parts), checkpoint=path)
    payload = torch.load(path, weights_only=False)
    payload["reward_model"]["weight"] = torch.zeros_like(payload["reward_model"]["weight"])  # back at the tie
    # re-sealed, as a file written before certificates would carry a valid one: its point is re-certified
    torch.save(with_checksum(payload), path)
    again = mi.fit_map(_posterior(parts), checkpoint=path)
    assert again.certified and again.steps > first.steps
    assert _close(again.log_posterior, first.log_posterior)
    reloaded = mi.fit_map(_posterior(parts), checkpoint=path)  # a certified checkpoint is only reloaded
    assert reloaded.steps == again.steps and reloaded.certified


def test_a_time_limit_is_the_calls_across_restarts():
    import time

    parts = _problem(0)
    started = time.perf_counter()
    result = mi.fit_map(
        _posterior(parts),
        restarts=40,
        generator=torch.Generator().manual_seed(0),
        timeout_sec=0.3,
        rtol=None,
        gtol=None,
        max_steps=10**6,  # no fit ends by itself before the limit, however fast the machine
    )
    elapsed = time.perf_counter() - started
    assert len(result.restarts) < 40  # restarts past the limit were not run
    # one evaluation and one certificate may overrun the limit, not 40 fits' worth of limits
    assert elapsed < 0.3 + 2.0, elapsed
    assert result.restarts[-1].status == mi.MAPStatus.TIMEOUT


def test_the_ray_test_keeps_huge_values_under_a_float32_default_dtype():
    """A run-off of |w| ~ 1e100 evaluates to ~1e107: in float32 that is inf, and no rise was seen."""
    from torch_mapirl.fitting._existence import rises_along_ray

    weight = torch.nn.Parameter(torch.tensor([1e100], dtype=torch.float64))

    def posterior():
        return weight.sum() * 1e7  # rises along θ → 2θ → 4θ

    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)
    try:
        assert rises_along_ray(posterior, [weight])
    finally:
        torch.set_default_dtype(default)


def test_int_seeds_are_generators_everywhere_randomness_enters():
    """``generator=0`` works as in ``Demonstrations.sample``, and means the same as a generator seeded 0."""
    parts = _problem(0)
    posterior = _posterior(parts, prior=mi.GaussianPrior(0.0, 0.5, low=-1.0, high=1.0))
    by_int = mi.fit_map(posterior, restarts=2, generator=0)
    seeded = mi.fit_map(
        _posterior(parts, prior=posterior.prior), restarts=2, generator=torch.Generator().manual_seed(0)
    )
    torch.testing.assert_close(by_int.weight, seeded.weight, rtol=0, atol=0)
    approximation = mi.laplace(posterior, by_int)
    torch.testing.assert_close(approximation.sample(5, 3), approximation.sample(5, torch.Generator().manual_seed(3)))
    for bad in ("0", 1.5, True):
        with pytest.raises(mi.errors.ArgumentError, match="generator must be a torch.Generator or an int seed"):
            approximation.sample(2, bad)
        with pytest.raises(mi.errors.ArgumentError, match="generator must be a torch.Generator or an int seed"):
            mi.fit_map(posterior, restarts=2, generator=bad)


def test_a_reward_whose_values_overflow_is_refused_not_solved_to_inf():
    parts = _problem(0)
    mdp = _posterior(parts).likelihood.mdp
    reward = torch.zeros(mdp.num_states)
    reward[3] = 1e308
    with pytest.raises(
        mi.errors.NonFiniteError, match=r"reward\[3\] = 1e\+308: values up to .* overflow torch.float64"
    ):
        mi.OptimalQ(mdp)(reward)
    with pytest.raises(mi.errors.NonFiniteError, match="rescale the reward"):
        mi.mdp.policy_iteration(mdp, reward)
    reward[3] = 1e300  # large but safe: solved
    assert bool(torch.isfinite(mi.OptimalQ(mdp)(reward)).all())


def test_a_rule_that_fires_at_the_step_cap_where_ascent_remains_is_not_converged():
    """At step 1 the renumbered gridworld stalls at θ = 0 (rtol fires) with no step left for the kink step."""
    result = mi.fit_map(_renumbered_gridworld([2, 0, 3, 1]), max_steps=1)
    assert result.status == mi.MAPStatus.MAX_STEPS and not result.certified
    assert result.stationarity.largest_gain > result.stationarity.tolerance
