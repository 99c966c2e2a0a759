"""γ = 1 with a finite horizon (Ziebart's MaxEnt, imitation's convention); infinite-horizon solvers refuse it."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import gridworld_problem


def test_undiscounted_finite_horizon_maxent_matches_discount_one_sums():
    mdp, weight, truth, policy, _ = gridworld_problem(4, 2, trajectories=4, horizon=6)
    undiscounted = mdp.with_discount(1.0)
    demos = mi.Demonstrations.sample(undiscounted, policy, 4, 6, 0)
    likelihood = mi.MaxEntLikelihood(undiscounted, demos, beta=1.0, horizon=6, aggregate="mean")
    value = likelihood(truth)
    # f_E = Σ_t R(s_t, a_t)/M − αᵀV_0 with V_t = logsumexp_a(R + T V_{t+1}), V_6 = 0, no discount
    S, A = mdp.num_states, mdp.num_actions
    values = torch.zeros(S, dtype=torch.float64)
    sa = truth[:, None].expand(S, A)
    for _ in range(6):
        values = torch.logsumexp(sa + undiscounted.expected_next(values), dim=-1)
    empirical = sum(float(truth[demos.states[m, : demos.lengths[m]]].sum()) for m in range(4)) / 4
    assert float(value) == pytest.approx(empirical - float(undiscounted.initial @ values), rel=1e-12)
    assert likelihood.offset_slope() == 0.0  # every trajectory is 6 steps: a constant cancels exactly
    reward = truth.clone().requires_grad_()
    (gradient,) = torch.autograd.grad(likelihood(reward), [reward])
    # ∂f_E/∂R = ρ̂_E − D (data minus expected visitation): both hold 6 steps of mass, so it sums to 0
    assert float(gradient.sum()) == pytest.approx(0.0, abs=1e-10) and float(gradient.abs().sum()) > 0


def test_infinite_horizon_solvers_refuse_discount_one():
    mdp, _, truth, policy, demos = gridworld_problem(4, 2, trajectories=2, horizon=5)
    undiscounted = mdp.with_discount(1.0)
    for call, name in [
        (lambda: mi.mdp.policy_iteration(undiscounted, truth), "policy_iteration"),
        (lambda: mi.mdp.value_iteration(undiscounted, truth), "value_iteration"),
        (lambda: mi.mdp.policy_evaluation(undiscounted, truth, policy), "policy_evaluation"),
        (lambda: mi.BoltzmannLikelihood(undiscounted, demos), "OptimalQ"),
        (lambda: mi.mdp.state_occupancy(undiscounted, policy), "factorize_policy"),
    ]:
        with pytest.raises(mi.errors.MDPValidationError, match=f"{name}.* needs discount < 1.*finite horizons only"):
            call()
    with pytest.raises(mi.errors.ArgumentError, match="pass horizon=H for γ = 1"):
        mi.mdp.soft_value_iteration(undiscounted, truth)
    finite = mi.mdp.state_occupancy(undiscounted, policy, horizon=5)
    assert float(finite.sum()) == pytest.approx(5.0)  # H steps, each of mass 1 (imitation counts H + 1 states)
