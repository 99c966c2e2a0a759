"""Diagnostics that speak: a sampler that has not mixed says so, and a summary table per coordinate."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import envs
from torch_mapirl.inference._convergence import ess_bulk, ess_tail
from torch_mapirl.inference._diagnostics import coordinate_summary, sampler_problems


def _posterior(beta=1.0):
    generator = torch.Generator().manual_seed(0)
    mdp = random_mdp(5, 2, discount=0.9, generator=generator, num_features=2)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(2, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=3, horizon=5, generator=generator)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=beta)
    return mi.LogPosterior(mi.LinearReward(mdp.features), mi.GaussianPrior(0.0, 1.0), likelihood)


def test_independent_draws_raise_nothing():
    draws = torch.randn(4, 1000, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert sampler_problems(draws, step_size=torch.full((4,), 0.5)) == []


def test_chains_that_disagree_are_named_with_rhat_and_ess():
    generator = torch.Generator().manual_seed(1)
    draws = torch.randn(2, 200, 2, generator=generator, dtype=torch.float64)
    draws[1] += 3.0  # the second chain sits elsewhere
    problems = sampler_problems(draws)
    assert any(p.startswith("R-hat is") and "(> 1.01)" in p for p in problems), problems
    sticky = torch.cumsum(torch.randn(1, 400, 1, generator=generator, dtype=torch.float64), dim=1)  # a random walk
    assert any("bulk ESS is" in p and "< 100 per chain" in p for p in sampler_problems(sticky))


def test_divergences_step_size_depth_and_frozen_coordinates_are_named():
    draws = torch.randn(2, 500, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    draws[..., 1] = 0.5  # never moved
    problems = sampler_problems(
        draws, divergences=3, step_size=torch.tensor([1e-5, 0.3]), leapfrog_per_iteration=900.0, max_tree_depth=10
    )
    text = " | ".join(problems)
    assert "coordinates [1] never moved" in text
    assert "3 divergent transitions" in text
    assert "step size collapsed to 1e-05" in text
    assert "900 leapfrog steps per iteration" in text and "cap of 1023 (NUTS(max_tree_depth=10))" in text


@pytest.mark.slow
def test_a_short_nuts_run_warns_and_a_long_one_does_not():
    posterior = _posterior()
    options = {"warmup_steps": 10, "num_chains": 2, "progress": False}
    with pytest.warns(mi.errors.SamplerWarning, match="sample_posterior: these draws are not reliable yet"):
        short = mi.sample_posterior(posterior, 8, generator=0, **options)
    assert short.problems()
    long = mi.sample_posterior(posterior, 400, generator=0, **(options | {"warmup_steps": 200}))  # warnings are errors
    assert long.problems() == []


def test_policy_walk_warns_about_a_short_walk():
    from torch_mapirl.baselines import PolicyWalk

    posterior = _posterior()
    posterior.prior = mi.GaussianPrior(0.0, 1.0, low=-1.0, high=1.0)
    with pytest.warns(mi.errors.SamplerWarning, match="PolicyWalk: .*bulk ESS"):
        PolicyWalk(posterior, num_samples=60, generator=0).run()


def test_bulk_and_tail_ess_of_independent_draws_are_near_the_draw_count():
    draws = torch.randn(4, 500, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    for ess in (ess_bulk(draws), ess_tail(draws)):
        assert bool(((ess > 1200) & (ess < 2800)).all()), ess


def test_summary_is_the_table_and_the_overview_its_extremes():
    draws = torch.randn(2, 300, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    samples = mi.PosteriorSamples(
        draws, "nuts", torch.ones(2), torch.zeros(2, dtype=torch.int64), torch.full((2,), 0.4), 3.0
    )
    columns = samples.summary()
    assert list(columns) == ["mean", "sd", "5%", "50%", "95%", "mcse_mean", "mcse_sd", "ess_bulk", "ess_tail", "r_hat"]
    assert all(torch.equal(columns[key], value) for key, value in coordinate_summary(draws).items())
    torch.testing.assert_close(columns["50%"], draws.reshape(-1, 3).median(0).values, atol=0.02, rtol=0)
    torch.testing.assert_close(columns["mcse_mean"], samples.mcse())
    lines = samples.summary_table(names=["a", "b", "c"]).splitlines()
    assert len(lines) == 4 and "mcse_mean" in lines[0] and lines[1].strip().startswith("a ")
    # the table's ESS column, printed whole, is the one the overview reduces
    assert lines[1].split()[8] == f"{float(columns['ess_bulk'][0]):.0f}"
    overview = samples.overview()
    assert overview["ess_min"] == float(columns["ess_bulk"].min())
    assert overview["rhat_max"] == float(columns["r_hat"].max())
    assert overview["seconds_per_effective_sample"] == 3.0 / overview["ess_min"]
    with pytest.raises(mi.errors.ArgumentError, match="names must give 3 coordinate names; got 2"):
        samples.summary_table(names=["a", "b"])
    # an even count of coordinates has the midpoint of the middle pair as its median ESS
    # (torch.median would report the lower one: the minimum, for two coordinates)
    no_divergences = torch.zeros(2, dtype=torch.int64)
    pair = mi.PosteriorSamples(draws[..., :2], "nuts", torch.ones(2), no_divergences, torch.ones(2), 3.0)
    assert pair.overview()["ess_median"] == pytest.approx(float(pair.ess().mean()), rel=1e-12)


def test_short_chains_get_a_positive_ess_everywhere_they_are_reported():
    # 2 chains x 10 draws of a 4-feature posterior gave ess_min -151 and a negative s/ESS before
    generator = torch.Generator().manual_seed(13)
    noise = torch.randn(2, 10, 4, generator=generator, dtype=torch.float64)
    draws = noise.clone()
    for t in range(1, 10):
        draws[:, t] = -0.8 * draws[:, t - 1] + noise[:, t]  # antithetic, as NUTS's draws often are
    samples = mi.PosteriorSamples(draws, "nuts", torch.ones(2), torch.zeros(2), torch.ones(2), 2.0)
    overview = samples.overview()
    assert overview["ess_min"] > 0 and overview["seconds_per_effective_sample"] > 0
    assert bool((samples.ess() <= 20 * torch.log10(torch.tensor(20.0))).all())
    for problem in samples.problems():
        assert "ESS is -" not in problem


def test_to_arviz_carries_the_draws_the_names_and_the_sampler_statistics():
    pytest.importorskip("arviz_base")  # installed by the test extra
    draws = torch.randn(3, 40, 2, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    samples = mi.PosteriorSamples(
        draws, "nuts", torch.tensor([0.8, 0.9, 0.7]), torch.tensor([0, 2, 0]), torch.tensor([0.3, 0.2, 0.4]), 1.0
    )
    data = samples.to_arviz(names=["w_goal", "w_wall"])
    theta = data["posterior"]["theta"]
    assert theta.dims == ("chain", "draw", "coordinate")
    assert list(theta.coords["coordinate"].values) == ["w_goal", "w_wall"]
    torch.testing.assert_close(torch.as_tensor(theta.values), draws)
    torch.testing.assert_close(torch.as_tensor(data["sample_stats"]["step_size"].values[:, 0]), samples.step_size)
    assert data["posterior"].attrs["divergences"] == 2 and data["posterior"].attrs["kernel"] == "nuts"
    with pytest.raises(mi.errors.ArgumentError, match="names must give 2 coordinate names; got 1"):
        samples.to_arviz(names=["w"])


def test_ess_refuses_too_few_draws_and_names_frozen_coordinates():
    two = mi.PosteriorSamples(
        torch.randn(1, 2, 2, dtype=torch.float64), "nuts", torch.ones(1), torch.zeros(1), torch.ones(1), 1.0
    )
    with pytest.raises(mi.errors.ArgumentError, match="at least 4 draws per chain; got 2"):
        two.ess()
    draws = torch.randn(2, 50, 2, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    draws[..., 0] = 0.25
    frozen = mi.PosteriorSamples(draws, "nuts", torch.ones(2), torch.zeros(2), torch.ones(2), 1.0)
    # as ArviZ: a constant coordinate's ESS is its draw count, so it hides nothing in the overview ...
    assert float(frozen.ess()[0]) == 100.0 and bool(torch.isnan(frozen.rhat()[0]))
    overview = frozen.overview()
    assert overview["ess_min"] == float(frozen.ess()[1]) and math.isfinite(overview["rhat_max"])
    # ... and the problems name it
    assert any("coordinates [0] never moved" in p for p in frozen.problems())
    assert frozen.problems() == sampler_problems(draws)
    with pytest.raises(mi.errors.ArgumentError, match=r"method must be one of \['bulk', 'mean', 'tail'\]"):
        frozen.ess("quantile")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_draws_in_memory_must_be_finite_as_their_files_must(bad):
    draws = torch.randn(2, 8, 3, dtype=torch.float64)
    draws[1, 4, 0] = bad
    with pytest.raises(mi.errors.ArgumentError, match=rf"samples\[1, 4, 0\] is {bad}: posterior draws must be finite"):
        mi.PosteriorSamples(draws, "nuts", torch.ones(2), torch.zeros(2), torch.ones(2), 1.0)
    with pytest.raises(mi.errors.ArgumentError, match=r"floating \(chains, draws, d\) tensor; got shape \(8, 3\)"):
        mi.PosteriorSamples(draws[0], "nuts", torch.ones(2), torch.zeros(2), torch.ones(2), 1.0)


def test_too_few_draws_to_judge_is_a_problem_not_a_crash():
    draws = torch.randn(2, 3, 2, generator=torch.Generator().manual_seed(14), dtype=torch.float64)
    assert any("only 3 draws per chain" in p for p in sampler_problems(draws))


def test_progress_lines_say_where_a_chain_is_and_how_long_it_has_left():
    import io
    from types import SimpleNamespace

    from torch_mapirl.inference._progress_lines import ProgressLines

    stream, seen = io.StringIO(), []
    lines = ProgressLines(1, 4, 100, 50, then=lambda *args: seen.append(args[-1]), interval=0.0, stream=stream)
    kernel = SimpleNamespace(step_size=0.03125)
    lines(kernel, {}, "Warmup", 59)
    lines(kernel, {}, "Sample [1]", 19)  # Pyro counts each stage from 0 (and names the chain)
    assert seen == [59, 19]  # the user's hook still sees every iteration
    first, second = stream.getvalue().splitlines()
    assert first.startswith("sample_posterior: chain 2/4, warm-up 60/100, step size 0.0312, ")
    assert "sampling 20/50" in second and "s left in this chain" in second
    # 100 warm-up and 25 draws of 150 iterations done in 30 s: 25 left, about 6 s
    assert lines.line("Sample", 24, 0.5, 30.0).endswith("30 s so far, about 6 s left in this chain")
    assert lines.line("Warmup", 49, 0.5, 10.0).endswith("10 s so far, about 20 s left in this chain")


def test_progress_takes_lines_and_refuses_anything_else():
    mdp = envs.gridworld_mdp(4, 2)
    demos = mi.Demonstrations(torch.tensor([[0, 1, 2]]), torch.tensor([[0, 1, 0]]))
    posterior = mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 0.5), mi.BoltzmannLikelihood(mdp, demos))
    samples = mi.sample_posterior(posterior, 4, warmup_steps=4, num_chains=1, progress="lines", generator=0, warn=False)
    assert samples.samples.shape == (1, 4, mdp.num_features)
    with pytest.raises(mi.errors.ArgumentError, match="progress must be True, False, 'lines' or None; got 'bar'"):
        mi.sample_posterior(posterior, 4, warmup_steps=4, progress="bar")
