"""Each baseline recovers an expert-consistent policy on small gridworlds (8×8, 4 block features)."""

from __future__ import annotations

import statistics

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import make_problem
from torch_mapirl.baselines import lp_irl, mmp, mwal, natpm

SEEDS = range(4)


@pytest.fixture(scope="module")
def problems():
    return [make_problem("gridworld", size=8, block=4, seed=seed) for seed in SEEDS]


def _losses(problems, fit):
    out = []
    for p in problems:
        weight = fit(p)
        out.append(mi.metrics.value_loss(p.mdp, p.true_reward, p.mdp.linear_reward(weight)))
    return out


def _zero_losses(problems):
    return _losses(problems, lambda p: torch.zeros(p.mdp.num_features))


@pytest.mark.parametrize(
    "name, fit",
    [
        (
            "MMP with Hamming loss",
            lambda p: mmp(p.mdp, p.demonstrations, loss="hamming", lam=1.0, step_size=0.01).weight,
        ),
        ("PlainPM", lambda p: natpm(p.mdp, p.demonstrations, policy_beta=10.0, steps=50, natural=False).weight),
        ("LP-IRL", lambda p: lp_irl(p.mdp, p.demonstrations, iterations=15).weight),
    ],
)
def test_baseline_policies_are_near_the_expert(problems, name, fit):
    losses = _losses(problems, fit)
    assert max(losses) < 0.2, (name, losses)
    assert all(loss < zero for loss, zero in zip(losses, _zero_losses(problems), strict=True)), name


def test_natpm_is_usually_near_the_expert(problems):
    # NatPM's metric is a pseudo-metric (docs/math.md, PlainPM and NatPM): typically close, occasionally far
    # (Table 2's V gap)
    losses = _losses(problems, lambda p: natpm(p.mdp, p.demonstrations, policy_beta=10.0, steps=50).weight)
    assert statistics.median(losses) < 0.2 and sum(loss < 0.2 for loss in losses) >= 3, losses


def test_mwal_mixture_is_near_the_expert(problems):
    for p in problems:
        optimal = float(p.mdp.initial @ mi.mdp.policy_iteration(p.mdp, p.true_reward).values)
        assert optimal - mwal(p.mdp, p.demonstrations, iterations=100).value(p.mdp, p.true_reward) < 0.6


def test_mmp_without_loss_collapses_under_either_horizon(problems):
    for horizon in ("match_data", "infinite"):
        assert bool((mmp(problems[0].mdp, problems[0].demonstrations, horizon=horizon).weight == 0).all())
