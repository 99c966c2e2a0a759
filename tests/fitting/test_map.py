"""LogPosterior and fit_map: optimizers, projection, stopping, resume, logging and errors."""

from __future__ import annotations

import functools
import math

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs


def _chain_posterior(prior=None, beta=1.1):
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)  # a1 in every state
    prior = prior or mi.GaussianPrior(torch.tensor([0.1, 1.0]), 1.0, 0.0, 1.0)
    model = mi.LinearReward(mdp, torch.tensor([0.5, 0.5]))
    return mdp, mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=beta))


def _grid_problem(seed=0, size=8, block=2, beta=10.0, mode="cached"):
    generator = torch.Generator().manual_seed(seed)
    mdp = envs.gridworld_mdp(size, block)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    truth = mdp.linear_reward(weight)
    demos = mi.Demonstrations.sample(mdp, mi.mdp.policy_iteration(mdp, truth).policy, 10, 50, generator)
    prior = mi.GaussianPrior(0.0, 0.1, -1.0, 1.0)
    model = mi.LinearReward(mdp, prior.sample((mdp.num_features,), generator))
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=beta, cache_mode=mode)
    return mdp, weight, mi.LogPosterior(model, prior, likelihood)


def test_posterior_is_prior_plus_likelihood():
    mdp, posterior = _chain_posterior()
    value = posterior()
    reward = posterior.reward_model()
    expected = posterior.prior(posterior.theta()) + posterior.likelihood(reward)
    torch.testing.assert_close(value, expected)
    torch.testing.assert_close(posterior.last_log_prior + posterior.last_log_likelihood, value.detach())


@pytest.mark.parametrize(
    "optimizer",
    [None, functools.partial(torch.optim.Adam, lr=0.05), functools.partial(torch.optim.SGD, lr=0.02)],
    ids=["lbfgs", "adam", "sgd"],
)
def test_map_on_the_chain_gives_the_true_policy(optimizer):
    mdp, posterior = _chain_posterior()
    result = mi.fit_map(posterior, optimizer, max_steps=300)
    assert result.status in (mi.MAPStatus.CONVERGED_RTOL, mi.MAPStatus.CONVERGED_GTOL, mi.MAPStatus.MAX_STEPS)
    torch.testing.assert_close(result.weight, torch.tensor([0.0, 1.0]), atol=2e-3, rtol=0)
    learned = posterior.reward_model().detach()
    assert mi.metrics.optimal_policy(mdp, learned).tolist() == [0] * 5
    assert result.history[-1] >= result.history[0]
    assert posterior.in_support()


def test_projection_keeps_the_uniform_map_in_the_box():
    mdp, posterior = _chain_posterior(prior=mi.UniformPrior(0.0, 1.0), beta=5.0)
    result = mi.fit_map(posterior, functools.partial(torch.optim.Adam, lr=0.1), max_steps=200)
    assert bool(((result.weight >= 0) & (result.weight <= 1)).all())
    torch.testing.assert_close(result.weight, torch.tensor([0.0, 1.0]), atol=1e-6, rtol=0)
    assert result.status == mi.MAPStatus.CONVERGED_GTOL  # projected gradient vanishes at the corner


def test_gridworld_map_b_g_is_accurate_and_the_cache_hits():
    mdp, weight, posterior = _grid_problem(size=24, block=4)
    result = mi.fit_map(posterior, max_steps=200)
    truth = mdp.linear_reward(weight)
    # the paper's MAP-B-G cell is 0.83 / 0.16 averaged over 10 sets; this set gives ≈0.66 / 0.27
    assert mi.metrics.value_loss(mdp, truth, posterior.reward_model().detach()) < 0.5
    assert mi.metrics.reward_error(weight, result.weight) < 1.0
    assert result.solver.hits > 0 and result.solver.solves == result.solver.misses


def test_neural_reward_over_features_trains_with_the_posterior_as_loss():
    generator = torch.Generator().manual_seed(3)
    mdp = envs.gridworld_mdp(8, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    truth = mdp.linear_reward(weight)
    demos = mi.Demonstrations.sample(mdp, mi.mdp.policy_iteration(mdp, truth).policy, 10, 50, generator)
    features = mdp.features.to_dense()

    class NeuralReward(torch.nn.Module):
        def __init__(self):
            super().__init__()
            torch.manual_seed(0)
            self.net = torch.nn.Sequential(torch.nn.Linear(16, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))

        def forward(self):
            return self.net(features).squeeze(-1)

    model = NeuralReward().double()
    posterior = mi.LogPosterior(model, mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
    optimizer = torch.optim.Adam(posterior.parameters(), lr=0.02)
    start = float(posterior().detach())
    before = mi.metrics.value_loss(mdp, truth, model().detach())
    for _ in range(150):
        optimizer.zero_grad()
        loss = -posterior()
        loss.backward()
        optimizer.step()
    assert float(posterior().detach()) > start + 50
    after = mi.metrics.value_loss(mdp, truth, model().detach())
    assert after < before and after < 1.0


def test_resumed_fit_equals_uninterrupted_fit_bit_for_bit(tmp_path):
    _, _, posterior = _grid_problem(seed=1)
    start = posterior.reward_model.weight.detach().clone()
    full = mi.fit_map(posterior, max_steps=30, rtol=None, gtol=None)

    _, _, posterior = _grid_problem(seed=1)
    assert torch.equal(posterior.reward_model.weight, start)
    path = tmp_path / "fit.pt"

    class Interrupt(Exception):
        pass

    def crash_at_17(info):
        if info.step == 17:
            raise Interrupt

    with pytest.raises(Interrupt):
        mi.fit_map(
            posterior, max_steps=30, rtol=None, gtol=None, checkpoint=path, checkpoint_every=5, callback=crash_at_17
        )
    _, _, posterior = _grid_problem(seed=1)  # a fresh process: nothing kept but the file
    resumed = mi.fit_map(posterior, max_steps=30, rtol=None, gtol=None, checkpoint=path, checkpoint_every=5)
    assert torch.equal(resumed.weight, full.weight)
    assert resumed.history == full.history and resumed.steps == 30
    again = mi.fit_map(_grid_problem(seed=1)[2], max_steps=30, checkpoint=path)  # finished: just reloads
    assert torch.equal(again.weight, full.weight) and again.status == full.status
    assert [p.name for p in tmp_path.iterdir()] == ["fit.pt"]


def test_adam_resume_also_matches(tmp_path):
    make = functools.partial(torch.optim.Adam, lr=0.01)
    full = mi.fit_map(_grid_problem(seed=2)[2], make, max_steps=20, rtol=None, gtol=None)
    path = tmp_path / "adam.pt"
    mi.fit_map(_grid_problem(seed=2)[2], make, max_steps=8, rtol=None, gtol=None, checkpoint=path)
    resumed = mi.fit_map(_grid_problem(seed=2)[2], make, max_steps=20, rtol=None, gtol=None, checkpoint=path)
    assert torch.equal(resumed.weight, full.weight)


def test_callback_can_stop_and_sees_every_step():
    _, posterior = _chain_posterior()
    seen = []
    result = mi.fit_map(
        posterior,
        functools.partial(torch.optim.SGD, lr=0.01),
        max_steps=50,
        callback=lambda info: seen.append(info.step) or info.step == 4,
    )
    assert seen == [0, 1, 2, 3, 4] and result.status == mi.MAPStatus.STOPPED_BY_CALLBACK and result.steps == 4


def test_non_finite_objective_names_the_step():
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[0]], [[0]])

    class Exploding(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.weight = torch.nn.Parameter(torch.tensor([0.1, 1.0]))

        def forward(self):
            return torch.exp(self.weight.sum() * 1000) * torch.ones(5)

    posterior = mi.LogPosterior(Exploding(), None, mi.BoltzmannLikelihood(mdp, demos))
    with pytest.raises(
        mi.errors.NonFiniteError, match=r"not finite at step 0, evaluation 1: reward\[0\] = inf is not finite"
    ):
        mi.fit_map(posterior, max_steps=5)


def test_fit_map_argument_errors():
    _, posterior = _chain_posterior()
    with pytest.raises(mi.errors.ArgumentError, match="max_steps must be an int >= 0"):
        mi.fit_map(posterior, max_steps=-1)
    with pytest.raises(mi.errors.ArgumentError, match="exactly the reward model's trainable parameters"):
        mi.fit_map(posterior, torch.optim.SGD([torch.nn.Parameter(torch.zeros(2))], lr=0.1))
    with pytest.raises(mi.errors.ArgumentError, match="not a torch Optimizer"):
        mi.fit_map(posterior, lambda params: "adam")
    with pytest.raises(mi.errors.ArgumentError, match="posterior must be a LogPosterior"):
        mi.fit_map(posterior.likelihood)
    with pytest.raises(mi.errors.ArgumentError, match="likelihood must be a Likelihood"):
        mi.LogPosterior(posterior.reward_model, None, posterior.prior)


def test_tensorboard_scalars_read_back(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    mdp, weight, posterior = _grid_problem(seed=4)
    logger = mi.TensorBoardLogger(tmp_path, true_weight=weight, eval_every=5, hparams={"beta": 10.0})
    result = mi.fit_map(posterior, max_steps=12, rtol=None, gtol=None, callback=logger)
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    expected = {
        "train/log_posterior",
        "train/log_likelihood",
        "train/log_prior",
        "train/grad_norm",
        "solver/cache_hit_rate",
        "solver/solves",
        "eval/reward_error",
        "eval/value_loss",
        "eval/policy_disagreement",
    }
    assert expected <= tags
    posterior_values = events.Scalars("train/log_posterior")
    assert [e.step for e in posterior_values] == list(range(13))
    assert posterior_values[-1].value == pytest.approx(result.log_posterior, rel=1e-6)
    errors = events.Scalars("eval/reward_error")
    assert [e.step for e in errors] == [0, 5, 10, 12]
    assert errors[-1].value == pytest.approx(mi.metrics.reward_error(weight, result.weight), rel=1e-6)
    assert math.isfinite(events.Scalars("eval/value_loss")[-1].value)
