"""``validate_args`` turns the per-call checks of rewards and log-likelihoods off in a block, and only there."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs


@pytest.fixture(scope="module")
def problem():
    generator = torch.Generator().manual_seed(0)
    mdp = envs.gridworld_mdp(4, 2)
    truth = mdp.linear_reward(envs.sample_gridworld_weights(mdp.num_features, generator))
    demos = mi.Demonstrations.sample(mdp, mi.policy_iteration(mdp, truth).policy, 3, 10, generator)
    return mdp, truth, demos


def test_a_nan_reward_is_named_with_the_checks_on_and_reaches_the_solver_with_them_off(problem):
    mdp, truth, _ = problem
    bad = truth.clone()
    bad[5] = float("nan")
    with pytest.raises(mi.errors.NonFiniteError, match=r"reward\[5\] = nan is not finite"):
        mi.OptimalQ(mdp)(bad)
    with mi.validate_args(False), pytest.raises(mi.errors.SolverError, match="non-finite"):
        mi.OptimalQ(mdp)(bad)  # unchecked: the solve itself is what fails now
    with pytest.raises(mi.errors.NonFiniteError):  # on again after the block, even one that raised
        mi.OptimalQ(mdp)(bad)


def test_an_overflowed_log_likelihood_is_refused_only_with_the_checks_on(problem):
    mdp, truth, demos = problem
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=1e308)
    with pytest.raises(mi.errors.NonFiniteError, match="overflowed"):
        likelihood(truth)
    with mi.validate_args(False):
        assert math.isnan(float(likelihood(truth)))


def test_good_inputs_give_the_same_values_either_way(problem):
    mdp, truth, demos = problem
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=10.0)
    reward = truth.clone().requires_grad_()
    checked = likelihood(reward)
    (checked_grad,) = torch.autograd.grad(checked, reward)

    @mi.validate_args(False)  # a decorator, too
    def unchecked():
        value = likelihood(reward)
        return value, torch.autograd.grad(value, reward)[0]

    value, grad = unchecked()
    assert torch.equal(value, checked) and torch.equal(grad, checked_grad)


def test_blocks_nest_and_the_default_can_be_set():
    assert mi.validate_args.is_enabled()
    with mi.validate_args(False):
        assert not mi.validate_args.is_enabled()
        with mi.validate_args(True):
            assert mi.validate_args.is_enabled()
        assert not mi.validate_args.is_enabled()
    try:
        mi.validate_args.set_default(False)
        assert not mi.validate_args.is_enabled()
        with mi.validate_args(True):
            assert mi.validate_args.is_enabled()
    finally:
        mi.validate_args.set_default(True)
    assert mi.validate_args.is_enabled()


@pytest.mark.parametrize("bad", ["no", 0, None])
def test_a_switch_that_is_not_a_bool_is_named(bad):
    with pytest.raises(mi.errors.ArgumentError, match=f"enabled must be True or False; got {bad!r}"):
        mi.validate_args(bad)
    with pytest.raises(mi.errors.ArgumentError, match="enabled must be True or False"):
        mi.validate_args.set_default(bad)
