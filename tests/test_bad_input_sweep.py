"""A sweep of bad and extreme inputs across the public API: each gets a named, clear error.

Every row is one argument with one broken rule (type, shape, range, NaN/Inf). The check is the
same for all: the library raises one of its own exceptions (or ``FileNotFoundError``), and the
message names the argument. Nothing may be accepted silently, and nothing may fail with a
raw ``AttributeError``/``IndexError``/``RuntimeError`` from deep inside.
"""

from __future__ import annotations

import functools
import re

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import gridworld_problem
from torch_mapirl import envs

NAN, INF = float("nan"), float("inf")


@functools.lru_cache(maxsize=1)
def _problem():
    mdp, _, truth, policy, demos = gridworld_problem(4, 2, trajectories=3, horizon=10)
    return mdp, truth, policy, demos


def _T(*shape, fill=1.0):
    t = torch.full(shape, fill, dtype=torch.float64)
    return t / t.sum(-1, keepdim=True)


def _posterior(prior=None, likelihood=None):
    mdp, _, _, demos = _problem()
    return mi.LogPosterior(
        mi.LinearReward(mdp),
        prior or mi.GaussianPrior(0.0, 0.1, -1.0, 1.0),
        likelihood or mi.BoltzmannLikelihood(mdp, demos),
    )


def _mdp():
    return _problem()[0]


def _frozen_lake_with(state: int, action: int, entries: list):
    import gymnasium as gym

    env = gym.make("FrozenLake-v1")
    env.unwrapped.P[state][action] = entries
    return env


def _reward_with(value, index=3):
    reward = _problem()[1].clone()
    reward[index] = value
    return reward


SWEEP = {
    # --- TabularMDP
    "mdp.transitions.nan": (
        lambda: mi.TabularMDP(_T(3, 2, 3).index_fill(0, torch.tensor([1]), NAN), 0.9),
        "transitions",
    ),
    "mdp.transitions.negative": (
        lambda: mi.TabularMDP(torch.tensor([[[1.5, -0.5]], [[0.5, 0.5]]], dtype=torch.float64), 0.9),
        "negative",
    ),
    "mdp.transitions.rows": (lambda: mi.TabularMDP(_T(3, 2, 3) * 1.1, 0.9), "sums to"),
    "mdp.transitions.shape": (lambda: mi.TabularMDP(_T(3, 2, 4), 0.9), "transitions"),
    "mdp.transitions.type": (lambda: mi.TabularMDP("not a tensor", 0.9), "transitions"),
    "mdp.transitions.int": (lambda: mi.TabularMDP(torch.ones(2, 1, 2, dtype=torch.int64), 0.9), "transitions"),
    "mdp.discount.above_one": (lambda: mi.TabularMDP(_T(3, 2, 3), 1.01), "discount must lie in \\[0, 1\\]"),
    "mdp.discount.one.infinite": (
        lambda: mi.mdp.policy_iteration(mi.TabularMDP(_T(3, 2, 3), 1.0), torch.zeros(3, dtype=torch.float64)),
        "policy_iteration solves the discounted infinite horizon, which needs discount < 1",
    ),
    "mdp.discount.one.optimal_q": (lambda: mi.OptimalQ(mi.TabularMDP(_T(3, 2, 3), 1.0)), "OptimalQ solves"),
    "mdp.discount.nan": (lambda: mi.TabularMDP(_T(3, 2, 3), NAN), "discount"),
    "mdp.discount.negative": (lambda: mi.TabularMDP(_T(3, 2, 3), -0.1), "discount"),
    "mdp.discount.str": (lambda: mi.TabularMDP(_T(3, 2, 3), "0.9"), "discount"),
    "mdp.initial.sum": (lambda: mi.TabularMDP(_T(3, 2, 3), 0.9, torch.tensor([0.5, 0.5, 0.5])), "initial"),
    "mdp.initial.shape": (lambda: mi.TabularMDP(_T(3, 2, 3), 0.9, torch.tensor([0.5, 0.5])), "initial"),
    "mdp.initial.nan": (lambda: mi.TabularMDP(_T(3, 2, 3), 0.9, torch.tensor([NAN, 0.5, 0.5])), "initial"),
    "mdp.features.nan": (
        lambda: mi.TabularMDP(_T(3, 2, 3), 0.9, None, torch.tensor([[NAN], [1.0], [1.0]])),
        "features",
    ),
    "mdp.features.shape": (lambda: mi.TabularMDP(_T(3, 2, 3), 0.9, None, torch.ones(4, 2)), "features"),
    # --- rewards and solvers
    "reward.nan": (lambda: mi.mdp.policy_iteration(_mdp(), _reward_with(NAN)), r"reward\[3\] = nan"),
    "reward.inf": (lambda: mi.mdp.value_iteration(_mdp(), _reward_with(INF)), r"reward\[3\] = inf"),
    "reward.shape": (
        lambda: mi.mdp.policy_iteration(_mdp(), torch.zeros(5, dtype=torch.float64)),
        "reward must have shape",
    ),
    "reward.int": (
        lambda: mi.mdp.policy_iteration(_mdp(), torch.zeros(16, dtype=torch.int64)),
        "reward must be a floating",
    ),
    "reward.optimal_q.nan": (lambda: mi.OptimalQ(_mdp())(_reward_with(NAN)), r"reward\[3\] = nan"),
    "reward.likelihood.nan": (
        lambda: mi.BoltzmannLikelihood(_mdp(), _problem()[3])(_reward_with(NAN)),
        r"reward\[3\] = nan",
    ),
    "reward.maxent.nan": (lambda: mi.MaxEntLikelihood(_mdp(), _problem()[3])(_reward_with(NAN)), r"reward\[3\] = nan"),
    "reward.value.inf": (lambda: mi.ValueLikelihood(_mdp(), _problem()[3])(_reward_with(-INF)), r"reward\[3\] = -inf"),
    "policy.range": (
        lambda: mi.mdp.policy_evaluation(_mdp(), _problem()[1], torch.full((16,), 7)),
        r"policy\[0\] = 7 is not an action",
    ),
    "policy.rows": (
        lambda: mi.mdp.policy_evaluation(_mdp(), _problem()[1], torch.full((16, 4), 0.3, dtype=torch.float64)),
        "sums to",
    ),
    "policy.initial.stochastic": (
        lambda: mi.mdp.policy_iteration(
            _mdp(), _problem()[1], initial_policy=torch.full((16, 4), 0.25, dtype=torch.float64)
        ),
        "initial_policy must be deterministic",
    ),
    "values.shape": (lambda: mi.mdp.q_from_values(_mdp(), _problem()[1], torch.zeros(3)), "values must have shape"),
    "soft.temperature": (
        lambda: mi.mdp.soft_value_iteration(_mdp(), _problem()[1], temperature=0.0),
        "temperature must be > 0",
    ),
    "soft.method": (lambda: mi.mdp.soft_value_iteration(_mdp(), _problem()[1], method="magic"), "method must be"),
    "soft.horizon": (
        lambda: mi.mdp.soft_value_iteration(_mdp(), _problem()[1], horizon=0),
        "horizon must be an int >= 1",
    ),
    "soft.max_iterations": (
        lambda: mi.mdp.soft_value_iteration(_mdp(), _problem()[1], max_iterations=-3),
        "max_iterations must be an int >= 1",
    ),
    "optimal_q.mode": (lambda: mi.OptimalQ(_mdp(), mode="fast"), "mode"),
    "optimal_q.cache_size": (lambda: mi.OptimalQ(_mdp(), 0), "cache_size"),
    "factorize.backend": (lambda: mi.mdp.factorize(torch.eye(2, dtype=torch.float64), "gpu"), "backend must be one of"),
    # refused when built, not at the first cache miss inside a fit
    "optimal_q.backend": (lambda: mi.OptimalQ(_mdp(), backend="gpu"), "backend must be one of .*got 'gpu'"),
    # --- demonstrations
    "demos.state.range": (lambda: mi.BoltzmannLikelihood(_mdp(), mi.Demonstrations([[99]], [[0]])), "99"),
    "demos.action.range": (lambda: mi.BoltzmannLikelihood(_mdp(), mi.Demonstrations([[0]], [[9]])), "9"),
    "demos.negative": (lambda: mi.Demonstrations([[-1]], [[0]]), "-1"),
    "demos.empty": (lambda: mi.Demonstrations([], []), "at least one trajectory"),
    "demos.ragged": (lambda: mi.Demonstrations([[0, 1]], [[0]]), "actions"),
    "demos.sample.count": (lambda: mi.Demonstrations.sample(_mdp(), _problem()[2], 0, 5, 0), "num_trajectories"),
    "demos.sample.horizon": (lambda: mi.Demonstrations.sample(_mdp(), _problem()[2], 2, 0, 0), "horizon"),
    # --- likelihoods
    "beta.zero": (lambda: mi.BoltzmannLikelihood(_mdp(), _problem()[3], beta=0.0), "beta must be a finite number > 0"),
    "beta.nan": (lambda: mi.BoltzmannLikelihood(_mdp(), _problem()[3], beta=NAN), "beta must be a finite number > 0"),
    "beta.inf": (lambda: mi.GameLikelihood(_mdp(), _problem()[3], beta=INF), "beta must be a finite number > 0"),
    "beta.str": (lambda: mi.ValueLikelihood(_mdp(), _problem()[3], beta="1"), "beta must be a real number"),
    "power": (lambda: mi.ValueLikelihood(_mdp(), _problem()[3], power=3), "power must be 1 or 2"),
    "policy_beta": (lambda: mi.PolicyMatchingLikelihood(_mdp(), _problem()[3], policy_beta=-1.0), "policy_beta"),
    "maxent.horizon": (lambda: mi.MaxEntLikelihood(_mdp(), _problem()[3], horizon=-2), "horizon"),
    "likelihood.mdp": (lambda: mi.BoltzmannLikelihood("mdp", _problem()[3]), "mdp must be a TabularMDP"),
    "likelihood.data": (lambda: mi.BoltzmannLikelihood(_mdp(), [[0]]), "demonstrations must be Demonstrations"),
    # --- priors
    "prior.scale.zero": (lambda: mi.GaussianPrior(0.0, 0.0), "scale"),
    "prior.scale.nan": (lambda: mi.LaplacePrior(0.0, NAN), "scale"),
    "prior.box.inverted": (lambda: mi.UniformPrior(1.0, -1.0), "low"),
    "prior.box.nan": (lambda: mi.GaussianPrior(0.0, 1.0, NAN, 1.0), "low"),
    "prior.loc.inf": (lambda: mi.GaussianPrior(INF, 1.0), "loc"),
    "prior.theta.shape": (lambda: mi.GaussianPrior(torch.zeros(3), 1.0)(torch.zeros(4)), "does not match prior loc"),
    # --- reward models and posterior
    "linear.init.shape": (lambda: mi.LinearReward(_mdp(), torch.zeros(3)), "weight must have shape \\(4,\\)"),
    "posterior.model": (
        lambda: mi.LogPosterior("model", None, mi.BoltzmannLikelihood(_mdp(), _problem()[3])),
        "reward_model must be an nn.Module",
    ),
    "posterior.prior.type": (
        lambda: mi.LogPosterior(mi.LinearReward(_mdp()), "flat", mi.BoltzmannLikelihood(_mdp(), _problem()[3])),
        "prior must be a Prior or None",
    ),
    # --- fit_map
    "fit.max_steps": (lambda: mi.fit_map(_posterior(), max_steps=-1), "max_steps must be an int >= 0"),
    "fit.timeout": (lambda: mi.fit_map(_posterior(), timeout_sec=NAN), "timeout_sec must be a finite number > 0"),
    "fit.checkpoint_every": (lambda: mi.fit_map(_posterior(), checkpoint_every=0), "checkpoint_every"),
    "fit.optimizer": (lambda: mi.fit_map(_posterior(), optimizer="adam"), "optimizer"),
    "fit.stopping": (lambda: mi.fit_map(_posterior(), stopping=[3]), "stopping criterion must be callable"),
    "fit.posterior": (lambda: mi.fit_map("posterior"), "posterior"),
    "fit.missing.checkpoint.dir": (
        lambda: mi.fit_map(_posterior(), max_steps=1, checkpoint="/proc/no/such/dir/fit.pt"),
        "fit.pt",
    ),
    # --- posterior inference
    "nuts.num_samples": (
        lambda: mi.sample_posterior(_posterior(), 0, warmup_steps=1),
        "num_samples must be an int >= 1",
    ),
    "nuts.warmup": (lambda: mi.sample_posterior(_posterior(), 2, warmup_steps=-1), "warmup_steps"),
    "nuts.kernel": (lambda: mi.sample_posterior(_posterior(), 2, warmup_steps=1, kernel="mh"), "kernel"),
    "nuts.chains": (lambda: mi.sample_posterior(_posterior(), 2, warmup_steps=1, num_chains=0), "num_chains"),
    "nuts.target_accept": (
        lambda: mi.inference.NUTS(target_accept=1.5),
        "target_accept",
    ),
    "laplace.result": (lambda: mi.laplace(_posterior(), result="map"), "result"),
    # --- metrics
    "metrics.reward_error.shape": (lambda: mi.metrics.reward_error(torch.zeros(3), torch.zeros(4)), "shape"),
    "metrics.value_loss.nan": (
        lambda: mi.metrics.value_loss(_mdp(), _reward_with(NAN), _problem()[1]),
        r"true_reward\[3\] = nan",
    ),
    # --- environments
    "gridworld.size": (lambda: envs.gridworld_mdp(0, 1), "size must be an int >= 1"),
    "gridworld.block": (lambda: envs.gridworld_mdp(4, 5), "block must be <= size"),
    "gridworld.slip": (lambda: envs.gridworld_mdp(4, 2, slip=1.5), "slip must lie in"),
    "gridworld.discount": (lambda: envs.gridworld_mdp(4, 2, discount=1.5), "discount"),
    "racetrack.map.rows": (lambda: envs.load_track("S..\n.G\n"), "row 1 has 2 cells"),
    "racetrack.map.cell": (lambda: envs.load_track("S.?\n..G\n"), "unknown cell '\\?'"),
    "racetrack.map.missing": (
        lambda: envs.load_track("/no/such/track.txt"),
        "racetrack map file '/no/such/track.txt' does not exist",
    ),
    # --- the second sweep's unclear errors (issue 24)
    "laplace.level.str": (lambda: mi.laplace(_posterior()).credible_interval(level="0.95"), "level must be a number"),
    "nuts.target_accept.str": (
        lambda: mi.inference.NUTS(target_accept="0.8"),
        "target_accept must be a number in \\(0, 1\\); got '0.8'",
    ),
    "nuts.max_tree_depth.zero": (
        lambda: mi.inference.NUTS(max_tree_depth=0),
        "max_tree_depth must be an int >= 1; got 0",
    ),
    "nuts.posterior.result": (
        lambda: mi.sample_posterior(mi.fit_map(_posterior(), max_steps=1), 4, warmup_steps=2),
        "posterior must be a LogPosterior; got MAPResult",
    ),
    "reward.batch.empty": (
        lambda: mi.BoltzmannLikelihood(_mdp(), _problem()[3])(torch.zeros(0, _mdp().num_states, dtype=torch.float64)),
        "reward is an empty batch",
    ),
    "reward.device.meta": (
        lambda: mi.OptimalQ(_mdp())(torch.zeros(_mdp().num_states, device="meta", dtype=torch.float64)),
        "reward is on the meta device",
    ),
    "study.worker.no_colon": (
        lambda: __import__("torch_mapirl.studies", fromlist=["run_tasks"]).run_tasks(
            [__import__("torch_mapirl.studies", fromlist=["Task"]).Task("/nonexistent/x.json", "pkg.mod.fn")]
        ),
        "worker 'pkg.mod.fn' must be 'module:function'",
    ),
    "to_tabular_mdp.entry.three_tuple": (
        lambda: envs.to_tabular_mdp(_frozen_lake_with(0, 0, [(1.0, 0, 0.0)])),
        "env.P\\[0\\]\\[0\\]\\[0\\] = \\(1.0, 0, 0.0\\) must be a 4-tuple",
    ),
    "to_tabular_mdp.entry.next_state": (
        lambda: envs.to_tabular_mdp(_frozen_lake_with(0, 0, [(1.0, 99, 0.0, False)])),
        "env.P\\[0\\]\\[0\\]\\[0\\] has next state 99, outside the 16 states",
    ),
}


@pytest.mark.parametrize("case", list(SWEEP))
def test_bad_input_gets_a_named_error(case):
    call, message = SWEEP[case]
    with pytest.raises((mi.errors.MapIRLError, FileNotFoundError)) as caught:
        call()
    assert re.search(message, str(caught.value)), f"{case}: {type(caught.value).__name__}: {caught.value}"


def test_the_sweep_is_broad():
    families = {case.split(".")[0] for case in SWEEP}
    assert len(SWEEP) >= 80 and len(families) >= 20


def test_to_tabular_mdp_accepts_a_gymnasium_id():
    model = envs.to_tabular_mdp("CliffWalking-v1")
    assert (model.mdp.num_states, model.mdp.num_actions) == (48, 4) and bool(model.terminal[47])
