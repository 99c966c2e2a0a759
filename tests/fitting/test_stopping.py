"""fit_map's parts: stopping criteria, the timeout, errors raised inside a fit, read-only callbacks."""

from __future__ import annotations

import functools
import itertools

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.fitting._fit_map import MAPStatus, fit_map
from torch_mapirl.fitting._stopping import (
    GradientTolerance,
    MaxSteps,
    RelativeTolerance,
    StoppingCriterion,
    Timeout,
)


def chain_posterior(model=None):
    """The chain of test_map: a1 demonstrated in every state, a truncated Gaussian prior."""
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)
    prior = mi.GaussianPrior(torch.tensor([0.1, 1.0]), 1.0, 0.0, 1.0)
    model = model or mi.LinearReward(mdp, torch.tensor([0.5, 0.5]))
    return mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.1))


class StopAtStep(StoppingCriterion):
    """Stops with ``status`` at ``step``; counts its resets."""

    def __init__(self, step, status=MAPStatus.STOPPED_BY_CRITERION):
        self.step, self.status, self.resets = step, status, 0

    def reset(self):
        self.resets += 1

    def __call__(self, info):
        return self.status if info.step >= self.step else None


def fake_clock():
    """A clock that advances one second per reading."""
    return functools.partial(next, itertools.count())


@pytest.mark.parametrize("status", [MAPStatus.STOPPED_BY_CRITERION, MAPStatus.CONVERGED_RTOL, "converged_gtol"])
def test_a_custom_criterion_stops_the_fit_with_its_status(status):
    criterion = StopAtStep(3, status)
    result = fit_map(chain_posterior(), max_steps=50, rtol=None, gtol=None, stopping=criterion)
    assert result.status == MAPStatus(status) and result.steps == 3 and len(result.history) == 4
    again = fit_map(chain_posterior(), max_steps=50, rtol=None, gtol=None, stopping=[criterion])
    assert criterion.resets == 2 and again.steps == 3 and torch.equal(again.weight, result.weight)


def test_a_plain_function_returning_a_bool_is_a_criterion():
    result = fit_map(chain_posterior(), max_steps=50, rtol=None, gtol=None, stopping=lambda info: info.step == 2)
    assert result.status == MAPStatus.STOPPED_BY_CRITERION and result.steps == 2


def test_builtin_rules_first_and_user_criteria_after_them():
    result = fit_map(chain_posterior(), max_steps=2, rtol=None, gtol=None, stopping=StopAtStep(2))
    assert result.status == MAPStatus.MAX_STEPS


def test_criterion_objects_reproduce_rtol_and_gtol_bit_for_bit():
    default = fit_map(chain_posterior(), functools.partial(torch.optim.Adam, lr=0.05), max_steps=300)
    explicit = fit_map(
        chain_posterior(),
        functools.partial(torch.optim.Adam, lr=0.05),
        max_steps=300,
        rtol=None,
        gtol=None,
        stopping=[RelativeTolerance(1e-9), GradientTolerance(1e-6), MaxSteps(10_000)],
    )
    assert torch.equal(explicit.weight, default.weight) and explicit.history == default.history
    assert (explicit.status, explicit.steps) == (default.status, default.steps)


def test_a_tiny_timeout_stops_with_the_timeout_status():
    result = fit_map(chain_posterior(), max_steps=50, timeout_sec=1e-9)
    assert result.status == MAPStatus.TIMEOUT and result.status.value == "timeout"
    assert result.steps == 0 and len(result.history) == 1


def test_timeout_counts_from_the_start_of_the_fit():
    result = fit_map(chain_posterior(), max_steps=50, rtol=None, gtol=None, stopping=Timeout(3, clock=fake_clock()))
    # readings: 0 when made, 1 at reset (the start), then 2, 3, 4 after steps 0, 1, 2
    assert result.status == MAPStatus.TIMEOUT and result.steps == 2


def test_a_timed_out_fit_resumes_bit_for_bit(tmp_path):
    full = fit_map(chain_posterior(), max_steps=10, rtol=None, gtol=None)
    path = tmp_path / "fit.pt"
    part = fit_map(
        chain_posterior(), max_steps=10, rtol=None, gtol=None, checkpoint=path, stopping=Timeout(3, clock=fake_clock())
    )
    assert part.status == MAPStatus.TIMEOUT and part.steps == 2
    resumed = fit_map(chain_posterior(), max_steps=10, rtol=None, gtol=None, checkpoint=path)
    assert resumed.status == MAPStatus.MAX_STEPS and resumed.steps == 10
    assert torch.equal(resumed.weight, full.weight) and resumed.history == full.history


@pytest.mark.parametrize(
    "options, message",
    [
        ({"timeout_sec": 0}, "timeout_sec must be a finite number > 0"),
        ({"timeout_sec": -1.0}, "timeout_sec must be a finite number > 0"),
        ({"timeout_sec": True}, "timeout_sec must be a finite number > 0"),
        ({"timeout_sec": "1"}, "timeout_sec must be a finite number > 0"),
        ({"rtol": -1e-9}, "rtol must be a finite number >= 0"),
        ({"gtol": float("nan")}, "gtol must be a finite number >= 0"),
        ({"stopping": "rtol"}, "stopping criterion must be callable"),
        ({"stopping": lambda info: 42}, "returned 42; expected a MAPStatus"),
        ({"callback": [print, "log"]}, "a callback must be callable"),
        ({"checkpoint_every": 0}, "checkpoint_every must be an int >= 1; got 0"),
    ],
)
def test_argument_errors(options, message):
    with pytest.raises(mi.errors.ArgumentError, match=message):
        fit_map(chain_posterior(), max_steps=5, **options)


class TwoArgumentError(mi.errors.SolverError):
    """An error whose class does not take one string (``type(error)(message)`` would fail)."""

    def __init__(self, code, detail):
        super().__init__(f"solver failed with code {code}: {detail}")
        self.code = code


class FailingReward(mi.LinearReward):
    """The chain's linear reward, raising on its ``fail_at``-th evaluation."""

    def __init__(self, error, fail_at):
        super().__init__(envs.chain_mdp(), torch.tensor([0.5, 0.5]))
        self.error, self.fail_at, self.calls = error, fail_at, 0

    def forward(self):
        self.calls += 1
        if self.calls == self.fail_at:
            raise self.error
        return super().forward()


@pytest.mark.parametrize(
    "error", [TwoArgumentError(7, "no convergence"), KeyError("missing")], ids=["two-argument", "builtin"]
)
def test_an_error_in_the_objective_keeps_its_type_and_names_the_step(error):
    with pytest.raises(type(error)) as caught:
        fit_map(chain_posterior(FailingReward(error, fail_at=1)), max_steps=5)
    assert caught.value is error and caught.value.args == error.args
    assert caught.value.__notes__ == ["raised while evaluating the log posterior at step 0, evaluation 1"]


def test_an_error_inside_the_optimizer_step_names_the_step():
    # L-BFGS's line search evaluates new points inside optimizer.step; the second evaluation is one
    error = TwoArgumentError(3, "line search")
    with pytest.raises(TwoArgumentError, match="code 3: line search") as caught:
        fit_map(chain_posterior(FailingReward(error, fail_at=2)), max_steps=5)
    assert caught.value.code == 3
    assert caught.value.__notes__ == [
        "raised inside optimizer.step (a line-search point) while taking step 1, evaluation 2"
    ]


def test_callbacks_run_without_grad_and_get_a_copy_of_theta():
    posterior = chain_posterior()
    seen = []

    def look(info):
        assert not torch.is_grad_enabled()
        assert torch.equal(info.theta, info.posterior.theta().detach())
        assert info.theta.data_ptr() != info.posterior.reward_model.weight.data_ptr()
        seen.append(info.theta.clone())
        info.theta.zero_()  # the copy is the callback's own

    plain = fit_map(chain_posterior(), max_steps=20)
    watched = fit_map(posterior, max_steps=20, callback=look)
    assert torch.equal(watched.weight, plain.weight) and watched.history == plain.history
    assert len(seen) == watched.steps + 1 and torch.equal(seen[-1], watched.weight)


def test_a_callback_that_changes_theta_is_an_error():
    def nudge(info):
        if info.step == 2:
            info.posterior.reward_model.weight.add_(0.1)

    with pytest.raises(mi.errors.ArgumentError, match="callback .*nudge changed θ at step 2"):
        fit_map(chain_posterior(), max_steps=20, rtol=None, gtol=None, callback=[lambda info: False, nudge])


def test_step_info_holds_a_snapshot_of_the_cache_counters():
    """A kept StepInfo does not change with later evaluations; the result's counters are the last step's."""
    seen = []
    posterior = chain_posterior()
    result = fit_map(posterior, callback=seen.append)
    misses = [info.cache_info.misses for info in seen]
    assert misses == sorted(misses) and misses[-1] >= 1
    first = seen[0].cache_info
    for _ in range(3):
        posterior.likelihood.optimal_q(posterior.reward_model() + torch.randn(5, dtype=torch.float64))
    assert seen[0].cache_info == first  # a snapshot, not a view of the live counters
    assert result.solver == seen[-1].cache_info


def test_lbfgs_settings_are_one_dict_used_by_every_lbfgs():
    from torch_mapirl.fitting import LBFGS_DEFAULTS, BoundedLBFGS, default_optimizer

    weight = torch.zeros(2, requires_grad=True)
    plain = default_optimizer([weight])
    bounded = default_optimizer([weight], [(torch.zeros(2), torch.ones(2))])
    assert isinstance(bounded, BoundedLBFGS)
    for optimizer in (plain, bounded.lbfgs):
        assert {key: optimizer.defaults[key] for key in LBFGS_DEFAULTS} == LBFGS_DEFAULTS
