"""Policies, Q*, the region test and the likelihoods under a constant shift and a positive scaling.

Adding ``c`` to every reward adds ``c/(1−γ)`` to every value and changes no policy; scaling by
``k > 0`` scales every value. The solvers take the reward's mid-range out before solving, and
ties are relative to the values' spread, so both hold to float64's resolution. The exact
cases use rewards on a 2⁻²⁰ grid, integer shifts up to 10⁸ and power-of-two scales, so that
``r + c`` and ``k·r`` are exact and any difference is the library's.
"""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_mapirl as mi
from tests.helpers import gridworld_problem, random_mdp

GRID = 2.0**-20


def _exact_reward(num_states, num_actions, state_only, seed):
    generator = torch.Generator().manual_seed(seed)
    shape = (num_states,) if state_only else (num_states, num_actions)
    uniform = torch.rand(shape, generator=generator, dtype=torch.float64) * 2 - 1
    return torch.round(uniform / GRID) * GRID


@settings(max_examples=30, deadline=None)
@given(
    num_states=st.integers(2, 8),
    num_actions=st.integers(2, 4),
    discount=st.floats(0.0, 0.97),
    seed=st.integers(0, 2**31 - 1),
    state_only=st.booleans(),
    shift=st.integers(-(10**8), 10**8),
    power=st.integers(-20, 20),
)
def test_policies_and_values_follow_shifts_and_scalings(
    num_states, num_actions, discount, seed, state_only, shift, power
):
    mdp = random_mdp(num_states, num_actions, discount=discount, generator=torch.Generator().manual_seed(seed))
    reward = _exact_reward(num_states, num_actions, state_only, seed)
    base = mi.mdp.policy_iteration(mdp, reward)
    shifted = mi.mdp.policy_iteration(mdp, reward + shift)
    scaled = mi.mdp.policy_iteration(mdp, reward * 2.0**power)
    assert torch.equal(shifted.policy, base.policy)
    assert torch.equal(scaled.policy, base.policy)
    offset = shift / (1 - mdp.discount)
    resolution = 1e-9 * float(base.q.max() - base.q.min()) + 8 * torch.finfo(torch.float64).eps * abs(offset)
    torch.testing.assert_close(shifted.q - offset, base.q, atol=resolution + 1e-12, rtol=0)
    torch.testing.assert_close(scaled.q, base.q * 2.0**power, atol=0, rtol=1e-12)
    # value iteration and the cached solver agree with policy iteration at every offset
    assert torch.equal(mi.mdp.value_iteration(mdp, reward + shift).policy, base.policy)
    solver = mi.OptimalQ(mdp)
    solver(reward)  # the cache holds the region of r: r + c must be answered from it, identically
    torch.testing.assert_close(solver(reward + shift), shifted.q, atol=0, rtol=0)
    assert solver.cache_info().hits == 1
    assert torch.equal(mi.OptimalQ(mdp).policy(reward + shift), base.policy)


def _likelihood_problem():
    mdp, _, truth, _, demos = gridworld_problem(exact_grid=GRID)
    return mdp, truth, demos


LIKELIHOODS = {
    "boltzmann": mi.BoltzmannLikelihood,
    "policy_matching": mi.PolicyMatchingLikelihood,
    "game": mi.GameLikelihood,
    "maxent": mi.MaxEntLikelihood,
    "value": mi.ValueLikelihood,
}


@pytest.mark.parametrize("name", list(LIKELIHOODS))
@pytest.mark.parametrize("shift", [-1e8, -12345.0, 3.0e7, 2.0**30])
def test_likelihoods_are_invariant_or_change_by_their_exact_offset_slope(name, shift):
    mdp, truth, demos = _likelihood_problem()
    likelihood = LIKELIHOODS[name](mdp, demos, beta=10.0)
    if name == "value":
        # f_V(r + c) = f_V(r) + k·c with k = Σρ̂_E − 1/(1−γ): truncated data see less of the offset
        gap, moved = likelihood.value_gap(truth), likelihood.value_gap(truth + shift)
        slope = likelihood.offset_slope()
        assert slope < 0
        torch.testing.assert_close(moved, gap + slope * shift, atol=1e-9 * abs(slope * shift), rtol=0)
        return
    slope = likelihood.offset_slope() if name == "maxent" else 0.0
    assert slope == 0.0  # every trajectory is as long as the horizon
    fresh = float(LIKELIHOODS[name](mdp, demos, beta=10.0)(truth + shift))
    warm = float(likelihood(truth))
    assert float(likelihood(truth + shift)) == pytest.approx(warm, rel=1e-12, abs=1e-12)
    assert fresh == pytest.approx(warm, rel=1e-12, abs=1e-12)


def test_maxent_offset_slope_is_the_data_mass_minus_the_horizon_mass():
    mdp, truth, _ = _likelihood_problem()
    policy = mi.mdp.policy_iteration(mdp, truth).policy
    ragged = mi.Demonstrations([[0, 1, 2], [3]], [[int(policy[0]), int(policy[1]), int(policy[2])], [int(policy[3])]])
    likelihood = mi.MaxEntLikelihood(mdp, ragged, beta=1.0, horizon=3, aggregate="mean")
    gamma = mdp.discount
    expected = ((1 + gamma + gamma**2) + 1) / 2 - (1 + gamma + gamma**2)
    assert likelihood.offset_slope() == pytest.approx(expected, rel=1e-12)
    moved = float(likelihood(truth + 1000.0))
    assert moved == pytest.approx(float(likelihood(truth)) + 1000.0 * expected, rel=1e-10)


@pytest.mark.parametrize("shift", [1e5, 1e6, -1e8, 1e8])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 7.3, 1e6])
def test_gridworld_policies_survive_inexact_shifts_and_scales(shift, scale):
    # true action gaps 0.003–0.34: float64 resolves them at every offset up to 1e8
    mdp, truth, _ = _likelihood_problem()
    base = mi.mdp.policy_iteration(mdp, truth).policy
    moved = truth * scale + shift * scale
    assert torch.equal(mi.mdp.policy_iteration(mdp, moved).policy, base)
    assert torch.equal(mi.mdp.value_iteration(mdp, moved).policy, base)
    assert mi.metrics.value_loss(mdp, truth, moved) == pytest.approx(0.0, abs=1e-9)


def test_fit_from_a_far_offset_reaches_the_same_policy():
    mdp, _, truth, _, demos = gridworld_problem()
    losses = []
    for start in (0.0, -1e8):
        model = mi.LinearReward(mdp, torch.full((mdp.num_features,), start, dtype=torch.float64))
        posterior = mi.LogPosterior(model, mi.GaussianPrior(0.0, 0.1), mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
        result = mi.fit_map(posterior)
        assert result.status in (mi.MAPStatus.CONVERGED_RTOL, mi.MAPStatus.CONVERGED_GTOL)
        losses.append(mi.metrics.value_loss(mdp, truth, posterior.reward_model().detach()))
    assert losses[1] == pytest.approx(losses[0], abs=1e-9)
    assert losses[0] < 0.2
