"""TabularMDP: construction from each layout, products, and every validation message."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp, random_transitions


def _csr(transitions: torch.Tensor) -> torch.Tensor:
    S, A, _ = transitions.shape
    return transitions.transpose(0, 1).reshape(A * S, S).to_sparse_csr()


def test_layouts_agree(generator):
    transitions = random_transitions(5, 3, generator, density=0.5)
    dense = mi.TabularMDP(transitions, 0.9)
    coo = mi.TabularMDP(transitions.to_sparse(), 0.9)
    csr = mi.TabularMDP(_csr(transitions), 0.9)
    assert (dense.num_states, dense.num_actions) == (5, 3)
    assert coo.is_sparse and csr.is_sparse and not dense.is_sparse
    assert csr.transition_matrix.crow_indices().dtype == torch.int32
    for mdp in (coo, csr):
        torch.testing.assert_close(mdp.transition_matrix.to_dense(), dense.transition_matrix)
    torch.testing.assert_close(dense.transitions, transitions)
    values = torch.randn(2, 5, generator=generator)
    for mdp in (coo, csr):
        torch.testing.assert_close(mdp.expected_next(values), dense.expected_next(values))
        torch.testing.assert_close(mdp.expected_next(values[0]), dense.expected_next(values[0]))
    weights = torch.rand(4, 5, 3, generator=generator)
    expected = torch.einsum("sat,bsa->bt", transitions, weights)
    for mdp in (dense, coo, csr):
        torch.testing.assert_close(mdp.expected_previous(weights), expected)
        torch.testing.assert_close(mdp.expected_previous(weights[1]), expected[1])


def test_expected_next_is_the_definition(generator):
    transitions = random_transitions(4, 2, generator)
    mdp = mi.TabularMDP(transitions, 0.5)
    values = torch.randn(4, generator=generator)
    torch.testing.assert_close(mdp.expected_next(values), torch.einsum("sat,t->sa", transitions, values))


def test_policy_matrix_dense_sparse_stochastic(generator):
    transitions = random_transitions(5, 3, generator, density=0.5)
    dense, sparse = mi.TabularMDP(transitions, 0.9), mi.TabularMDP(transitions.to_sparse(), 0.9)
    policy = torch.tensor([0, 2, 1, 1, 0])
    expected = transitions[torch.arange(5), policy]
    torch.testing.assert_close(dense.policy_matrix(policy), expected)
    torch.testing.assert_close(sparse.policy_matrix(policy).to_dense(), expected)
    stochastic = torch.softmax(torch.randn(5, 3, generator=generator), -1)
    expected = torch.einsum("sa,sat->st", stochastic, transitions)
    torch.testing.assert_close(dense.policy_matrix(stochastic), expected)
    torch.testing.assert_close(sparse.policy_matrix(stochastic).to_dense(), expected)


def test_to_moves_dtype_and_keeps_int32_indices(generator):
    mdp = random_mdp(5, 2, sparse=True, generator=generator, num_features=3)
    single = mdp.to(dtype=torch.float32)
    assert single.dtype == torch.float32 and single.initial.dtype == torch.float32
    assert single.features.dtype == torch.float32
    assert single.transition_matrix.crow_indices().dtype == torch.int32
    assert single.discount == mdp.discount
    with pytest.raises(mi.errors.MDPTypeError, match="float32 or torch.float64"):
        mdp.to(dtype=torch.float16)


def test_features_state_and_state_action(generator):
    transitions = random_transitions(4, 2, generator)
    phi = torch.rand(4, 3, generator=generator)
    weight = torch.randn(3, generator=generator)
    for features in (phi, phi.to_sparse(), phi.to_sparse_csr()):
        mdp = mi.TabularMDP(transitions, 0.9, None, features)
        assert mdp.num_features == 3 and mdp.feature_kind == "state"
        torch.testing.assert_close(mdp.linear_reward(weight), phi @ weight)
        torch.testing.assert_close(mdp.linear_reward(weight.expand(2, 3)), (phi @ weight).expand(2, 4))
        occupancy = torch.rand(4, 2, generator=generator)
        torch.testing.assert_close(mdp.feature_expectations(occupancy), phi.t() @ occupancy.sum(1))
    phi_sa = torch.rand(4, 2, 3, generator=generator)
    for features in (phi_sa, phi_sa.to_sparse()):
        mdp = mi.TabularMDP(transitions, 0.9, None, features)
        assert mdp.feature_kind == "state_action"
        torch.testing.assert_close(mdp.linear_reward(weight), phi_sa @ weight)
        occupancy = torch.rand(4, 2, generator=generator)
        torch.testing.assert_close(mdp.feature_expectations(occupancy), torch.einsum("sak,sa->k", phi_sa, occupancy))
    boolean = mi.TabularMDP(transitions, 0.9, None, torch.eye(4, dtype=torch.bool))
    assert boolean.features.dtype == torch.float64


def test_default_initial_is_uniform(generator):
    mdp = mi.TabularMDP(random_transitions(4, 2, generator), 0.9)
    torch.testing.assert_close(mdp.initial, torch.full((4,), 0.25))


def test_numpy_input_is_accepted(generator):
    transitions = random_transitions(3, 2, generator).numpy()
    mdp = mi.TabularMDP(transitions, np.float64(0.9), np.array([1.0, 0.0, 0.0]))
    assert mdp.num_states == 3 and mdp.discount == 0.9


# ------------------------------------------------------------------------------ bad input
def _valid(generator):
    return random_transitions(4, 2, generator)


@pytest.mark.parametrize(
    "make, error, message",
    [
        (lambda T: T[0], mi.errors.MDPValidationError, r"must be 3-D \(S, A, S\).*got shape \(2, 4\)"),
        (lambda T: T[:, :, :0], mi.errors.MDPValidationError, r"must be non-empty; got shape \(4, 2, 0\)"),
        (lambda T: T[:, :0, :], mi.errors.MDPValidationError, r"non-empty"),
        (lambda T: T[:3], mi.errors.MDPValidationError, r"equal first and last dims; got \(3, 2, 4\)"),
        (
            lambda T: T.to(torch.int64),
            mi.errors.MDPTypeError,
            r"floating tensor \(float32 or float64\); got torch.int64",
        ),
        (lambda T: T.to(torch.float16), mi.errors.MDPTypeError, r"got torch.float16"),
    ],
)
def test_transition_shape_and_type_errors(generator, make, error, message):
    with pytest.raises(error, match=message):
        mi.TabularMDP(make(_valid(generator)), 0.9)


def test_transition_value_errors_name_first_offender(generator):
    T = _valid(generator)
    bad = T.clone()
    bad[2, 1, 3] = float("nan")
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[2, 1, 3] = nan is not finite")):
        mi.TabularMDP(bad, 0.9)
    bad = T.clone()
    bad[1, 0, 0] = float("inf")
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[1, 0, 0] = inf is not finite")):
        mi.TabularMDP(bad, 0.9)
    bad = T.clone()
    bad[3, 1, 2] = -0.25
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[3, 1, 2] = -0.25 is negative")):
        mi.TabularMDP(bad, 0.9)
    bad = T.clone()
    bad[3, 1] *= 1.1
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[3, 1, :] sums to 1.1, expected 1")):
        mi.TabularMDP(bad, 0.9)


def test_sparse_transition_errors_use_state_action_indices(generator):
    T = _valid(generator)
    bad = T.clone()
    bad[2, 1] *= 0.5
    for layout in (bad.to_sparse(), _csr(bad)):
        with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[2, 1, :] sums to 0.5")):
            mi.TabularMDP(layout, 0.9)
    bad = T.clone()
    bad[1, 1, 2] = -0.5
    for layout in (bad.to_sparse(), _csr(bad)):
        with pytest.raises(mi.errors.MDPValidationError, match=re.escape("transitions[1, 1, 2] = -0.5 is negative")):
            mi.TabularMDP(layout, 0.9)
    with pytest.raises(mi.errors.MDPValidationError, match=r"\(S\*A, S\).*got \(7, 4\)"):
        mi.TabularMDP(torch.ones(7, 4).to_sparse_csr(), 0.9)


def test_row_sum_tolerance_depends_on_dtype(generator):
    T = _valid(generator)
    nudged = T.clone()
    nudged[0, 0, 0] += 1e-7  # fine for float32 rounding, far too much for float64
    mi.TabularMDP(nudged.to(torch.float32), 0.9)
    with pytest.raises(mi.errors.MDPValidationError, match="tolerance 1e-10"):
        mi.TabularMDP(nudged, 0.9)


@pytest.mark.parametrize(
    "discount, error, message",
    [
        (
            1.5,
            mi.errors.MDPValidationError,
            r"discount must lie in \[0, 1\] \(1 for finite-horizon use only\); got 1.5",
        ),
        (-0.1, mi.errors.MDPValidationError, r"got -0.1"),
        (float("nan"), mi.errors.MDPValidationError, r"got nan"),
        (True, mi.errors.MDPTypeError, r"discount must be a real number; got bool"),
        ("0.9", mi.errors.MDPTypeError, r"got str"),
        (torch.tensor([0.9, 0.8]), mi.errors.MDPValidationError, r"scalar"),
    ],
)
def test_discount_errors(generator, discount, error, message):
    with pytest.raises(error, match=message):
        mi.TabularMDP(_valid(generator), discount)


def test_discount_zero_and_tensor_accepted(generator):
    assert mi.TabularMDP(_valid(generator), 0).discount == 0.0
    assert mi.TabularMDP(_valid(generator), torch.tensor(0.5)).discount == 0.5


@pytest.mark.parametrize(
    "initial, message",
    [
        (torch.tensor([0.5, 0.5, 0.0]), r"initial must have shape \(4,\) to match transitions; got \(3,\)"),
        (torch.tensor([0.5, 0.6, 0.0, 0.0]), r"initial sums to 1.1, expected 1"),
        (torch.tensor([0.5, 0.7, -0.2, 0.0]), re.escape("initial[2] = -0.2 is negative")),
        (torch.tensor([0.5, float("nan"), 0.5, 0.0]), re.escape("initial[1] = nan is not finite")),
    ],
)
def test_initial_errors(generator, initial, message):
    with pytest.raises(mi.errors.MDPValidationError, match=message):
        mi.TabularMDP(_valid(generator), 0.9, initial)


@pytest.mark.parametrize(
    "features, message",
    [
        (torch.ones(3, 2), r"features must have shape \(S, K\) = \(4, K\) or \(S, A, K\) = \(4, 2, K\); got \(3, 2\)"),
        (torch.ones(4, 3, 2), r"got \(4, 3, 2\)"),
        (torch.ones(4), r"got \(4,\)"),
        (torch.ones(4, 0), r"at least one column"),
    ],
)
def test_feature_shape_errors(generator, features, message):
    with pytest.raises(mi.errors.MDPValidationError, match=message):
        mi.TabularMDP(_valid(generator), 0.9, None, features)


def test_feature_value_errors(generator):
    phi = torch.ones(4, 2)
    phi[3, 1] = float("inf")
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("features[3, 1] = inf is not finite")):
        mi.TabularMDP(_valid(generator), 0.9, None, phi)
    with pytest.raises(mi.errors.MDPValidationError, match=re.escape("features[3, 1] = inf is not finite")):
        mi.TabularMDP(_valid(generator), 0.9, None, phi.to_sparse())
    with pytest.raises(mi.errors.MDPTypeError, match="real tensor"):
        mi.TabularMDP(_valid(generator), 0.9, None, torch.ones(4, 2, dtype=torch.complex64))


def test_linear_reward_errors(generator):
    mdp = mi.TabularMDP(_valid(generator), 0.9, None, torch.ones(4, 3))
    with pytest.raises(mi.errors.MDPValidationError, match=r"weight must have shape \(\.\.\., 3\).*got \(2,\)"):
        mdp.linear_reward(torch.ones(2))
    with pytest.raises(mi.errors.MDPValidationError, match="has none"):
        mi.TabularMDP(_valid(generator), 0.9).linear_reward(torch.ones(2))
