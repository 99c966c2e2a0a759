"""The convergence statistics against ArviZ's (arviz-stats), to 1e-8, on the chains that broke the old ESS."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from arviz_stats.base import array_stats
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_mapirl as mi
from torch_mapirl.inference._convergence import (
    convergence_columns,
    ess_bulk,
    ess_mean,
    ess_tail,
    mcse_mean,
    mcse_sd,
    rhat_rank,
)


def _ar1(phi: float, chains: int, draws: int, d: int, seed: int) -> np.ndarray:
    """AR(1) chains x_t = φ x_{t−1} + ε_t; φ < 0 is the antithetic pattern NUTS makes on near-Gaussian targets."""
    noise = np.random.default_rng(seed).standard_normal((chains, draws, d))
    x = np.empty_like(noise)
    x[:, 0] = noise[:, 0]
    for t in range(1, draws):
        x[:, t] = phi * x[:, t - 1] + noise[:, t]
    return x


def _reference(x: np.ndarray) -> dict[str, np.ndarray]:
    axes = {"chain_axis": 0, "draw_axis": 1}
    with np.errstate(invalid="ignore", divide="ignore"):  # ArviZ divides 0/0 on a constant coordinate
        return _reference_values(x, axes)


def _reference_values(x: np.ndarray, axes: dict) -> dict[str, np.ndarray]:
    return {
        "bulk": array_stats.ess(x, method="bulk", **axes),
        "tail": array_stats.ess(x, method="tail", prob=(0.05, 0.95), **axes),
        "mean": array_stats.ess(x, method="mean", **axes),
        "rhat": array_stats.rhat(x, method="rank", **axes),
        "mcse_mean": array_stats.mcse(x, method="mean", **axes),
        "mcse_sd": array_stats.mcse(x, method="sd", **axes),
    }


def _ours(x: np.ndarray) -> dict[str, np.ndarray]:
    draws = torch.as_tensor(x)
    functions = {"bulk": ess_bulk, "tail": ess_tail, "mean": ess_mean, "rhat": rhat_rank}
    functions |= {"mcse_mean": mcse_mean, "mcse_sd": mcse_sd}
    return {key: function(draws).numpy() for key, function in functions.items()}


def _constant_second_coordinate() -> np.ndarray:
    x = np.random.default_rng(7).standard_normal((4, 50, 2))
    x[..., 1] = 0.3
    return x


def _ties() -> np.ndarray:
    return np.random.default_rng(8).integers(0, 3, size=(3, 60, 2)).astype(float)  # many tied ranks


CASES = {
    "iid": lambda: np.random.default_rng(0).standard_normal((4, 400, 3)),
    "random walk": lambda: np.cumsum(np.random.default_rng(1).standard_normal((4, 400, 3)), axis=1),
    "antithetic AR(1) phi=-0.3": lambda: _ar1(-0.3, 4, 400, 3, seed=2),
    "antithetic AR(1) phi=-0.9": lambda: _ar1(-0.9, 4, 400, 3, seed=3),
    "short antithetic, 2 x 10": lambda: _ar1(-0.7, 2, 10, 4, seed=4),
    "sticky AR(1) phi=0.95": lambda: _ar1(0.95, 4, 300, 2, seed=5),
    "4 draws": lambda: np.random.default_rng(6).standard_normal((3, 4, 2)),
    "5 draws (odd: the middle one is dropped)": lambda: _ar1(0.3, 2, 5, 2, seed=9),
    "one chain": lambda: _ar1(0.5, 1, 101, 3, seed=10),
    "a constant coordinate": _constant_second_coordinate,
    "tied values": _ties,
    "chains far apart": lambda: np.random.default_rng(11).standard_normal((3, 80, 2)) + np.arange(3)[:, None, None],
}


@pytest.mark.parametrize("case", list(CASES))
def test_every_statistic_agrees_with_arviz(case):
    x = CASES[case]()
    reference, ours = _reference(x), _ours(x)
    for key in reference:
        expected = np.asarray(reference[key], dtype=float)
        # atol: ArviZ's sd of a constant coordinate is ~1e-18, not 0
        np.testing.assert_allclose(ours[key], expected, rtol=1e-8, atol=1e-15, equal_nan=True, err_msg=key)
    # the one-pass table is the functions' numbers exactly
    draws = torch.from_numpy(x)
    single = {"mcse_mean": mcse_mean, "mcse_sd": mcse_sd, "ess_bulk": ess_bulk, "ess_tail": ess_tail}
    single["r_hat"] = rhat_rank
    for key, column in convergence_columns(draws).items():
        torch.testing.assert_close(column, single[key](draws), rtol=0, atol=0, equal_nan=True, msg=key)


def test_the_antithetic_chains_that_broke_the_old_estimator_get_a_bounded_positive_ess():
    # the old estimator (Geyer's sequence without truncation and floor) gave -3e5 ... +6e5 here
    for seed in range(10):
        x = _ar1(-0.95, 4, 400, 5, seed=seed)
        bulk = ess_bulk(torch.as_tensor(x))
        total = x.shape[0] * x.shape[1]
        assert bool(((bulk > 0) & (bulk <= total * math.log10(total) + 1e-9)).all()), bulk


def test_one_chain_has_no_rhat_and_a_constant_coordinate_has_the_draw_count_as_its_ess():
    assert bool(torch.isnan(rhat_rank(torch.as_tensor(_ar1(0.5, 1, 50, 2, seed=12)))).all())
    constant = torch.as_tensor(_constant_second_coordinate())
    assert float(ess_bulk(constant)[1]) == 200.0 and bool(torch.isnan(rhat_rank(constant)[1]))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_draw_is_refused_with_its_place(bad):
    draws = torch.randn(2, 20, 3, dtype=torch.float64)
    draws[1, 7, 2] = bad
    refusal = rf"draws\[1, 7, 2\] is {bad}: posterior draws must be finite"
    for function in (ess_bulk, ess_tail, ess_mean, rhat_rank, mcse_mean, mcse_sd, convergence_columns):
        with pytest.raises(mi.errors.ArgumentError, match=refusal):
            function(draws)
    # ArviZ answers NaN for a NaN draw, which says nothing of where it is
    if math.isnan(bad):
        assert math.isnan(float(array_stats.ess(draws.numpy(), chain_axis=0, draw_axis=1)[2]))


def test_too_few_draws_and_malformed_draws_are_refused():
    with pytest.raises(mi.errors.ArgumentError, match="at least 4 draws per chain; got 3"):
        ess_bulk(torch.randn(2, 3, 1, dtype=torch.float64))
    with pytest.raises(mi.errors.ArgumentError, match=r"floating \(chains, draws, d\) tensor; got shape \(20, 3\)"):
        rhat_rank(torch.randn(20, 3))
    with pytest.raises(mi.errors.ArgumentError, match="floating .* got a list"):
        mcse_mean([[[1.0]]])


@settings(max_examples=60, deadline=None)
@given(
    phi=st.floats(-0.99, 0.99),
    chains=st.integers(1, 4),
    draws=st.integers(4, 60),
    seed=st.integers(0, 2**31 - 1),
)
def test_ess_is_never_negative_nor_above_its_cap_and_matches_arviz(phi, chains, draws, seed):
    x = _ar1(phi, chains, draws, 2, seed=seed)
    ours = ess_bulk(torch.as_tensor(x)).numpy()
    total = chains * 2 * (draws // 2)
    assert (ours > 0).all() and (ours <= total * math.log10(total) * (1 + 1e-12)).all()
    np.testing.assert_allclose(ours, array_stats.ess(x, chain_axis=0, draw_axis=1), rtol=1e-8)


def test_a_long_chain_needs_linear_memory():
    # a 10^5-step PolicyWalk chain: an N x N lag mask (Pyro's) would need ~10^11 bytes
    long = torch.randn(1, 100_000, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64).cumsum(1)
    assert ess_bulk(long).shape == (2,) and bool((ess_bulk(long) > 0).all())
