"""Policy iteration's inner steps behind one interface: on NumPy arrays where they apply, else in torch.

``improve_policy`` (Howard's loop) and the region test of
[`OptimalQ`][torch_mapirl.OptimalQ] run the same three steps over and over: evaluate a policy
with its factorization, compare ``Q^π`` with ``V^π`` against the tie threshold, take the
greedy step. [`policy_loop`][] gives the NumPy loop (kept on the MDP) for sparse float64
CPU MDPs whose policies share a pattern (bit-identical, several times cheaper per step on the
paper's sizes), and the torch loop, the reference, everywhere else.

The NumPy loop ([`NumpyLoop`][]). Profiled at the paper's sizes (144–1024 states), one
evaluation of a log posterior spent most of its time not in SuperLU but in the loop around it: a
factorization, a solve, ``Q = R + γTV``, a tie threshold and a greedy step per policy-iteration
step, each a handful of torch ops of a few microseconds of dispatch on arrays of a few hundred
entries. This loop does the same
arithmetic on the NumPy views of the same buffers, where an op costs about a microsecond:

* the policy's rows of the pre-permuted system are gathered and handed to SuperLU directly
  (``SparseLU.from_canonical``: they are canonical already, which ``splu`` would check again);
* ``T V`` stays torch's CSR mat-vec (a zero-copy view each way), so ``Q`` has the same bits as
  ``q_of_checked``; every other step is an elementwise op or a reduction whose result does not
  depend on the order of summation, so the loop returns bit for bit what the torch loop
  returns (tested), and the torch loop stays the reference.

It applies where the MDP's [`SharedOrdering`][torch_mapirl.mdp.SharedOrdering]
applies (the policies' systems share one pattern), which is the gridworlds' and the toy-text
envs' case; anywhere else the torch loop runs.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.mdp._checks import CheckedReward, tie_rtol
from torch_mapirl.mdp._linalg import Factorization, PermutedFactorization, SharedOrdering, _finite
from torch_mapirl.mdp._policies import (
    PolicyValues,
    factored_policy_values,
    factorize_policy,
    greedy_policy,
    shared_ordering,
    tie_threshold_float,
)
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = ["policy_loop", "numpy_loop_for", "TorchLoop", "NumpyLoop", "NumpyPolicyLoop"]

# How many units of rounding of the largest value a difference must exceed to count (as tie_threshold).
_RESOLUTION = 16 * float(np.finfo(np.float64).eps)


class NumpyLoop:
    """Factor, evaluate and improve deterministic policies of one MDP on NumPy arrays.

    Built by [`of`][] from the MDP's [`SharedOrdering`][torch_mapirl.mdp.SharedOrdering] and kept
    on the MDP. Its [`evaluate`][], [`greedy`][] and [`improve`][] need float64, since the tie
    threshold is computed in Python floats ([`policy_loop`][] hands the loop out only then).

    Args:
        mdp: A sparse float64 CPU MDP.
        ordering: Its shared ordering.
    """

    def __init__(self, mdp: TabularMDP, ordering: SharedOrdering) -> None:
        self.num_states, self.num_actions, self.discount = mdp.num_states, mdp.num_actions, mdp.discount
        self.matrix = mdp._matrix  # (A·S, S) CSR: torch's mat-vec keeps Q's bits those of q_of_checked
        self.matrix_t = mdp.transition_matrix_t
        self.ordering = ordering
        self.order_np, self.position_np, self.states = ordering.order_np, ordering.position_np, ordering.states
        self.rtol = tie_rtol(mdp.dtype)

    @classmethod
    def of(cls, mdp: TabularMDP, ordering: SharedOrdering) -> NumpyLoop:
        """The loop of ``mdp`` for its ``ordering``, made once and kept on the MDP."""
        loop = mdp._numpy_loop
        if loop is None or loop.ordering is not ordering:
            loop = mdp._numpy_loop = cls(mdp, ordering)
        return loop

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, reward: np.ndarray, policy: np.ndarray, factorization) -> tuple[np.ndarray, np.ndarray]:
        """``(Q^π, V^π)`` of ``policy`` under ``reward`` (``(S,)`` or ``(S, A)``) with its factorization."""
        S, A = self.num_states, self.num_actions
        step_reward = reward if reward.ndim == 1 else reward[self.states, policy]
        lu = factorization.inner._lu
        values = lu.solve(step_reward[self.order_np], trans="T")[self.position_np]
        if not np.isfinite(values).all():
            _finite(torch.from_numpy(values), "sparse LU")  # raises the solvers' SolverError
        future = (self.matrix @ torch.from_numpy(values)).numpy()
        q = np.empty((S, A))
        np.multiply(future.reshape(A, S).T, self.discount, out=q)
        q += reward[:, None] if reward.ndim == 1 else reward
        return q, values

    def threshold(self, q: np.ndarray) -> float:
        """``tie_threshold_float`` of ``q``, the same float."""
        low, high = float(q.min()), float(q.max())
        return max((high - low) * self.rtol, max(abs(low), abs(high)) * _RESOLUTION)

    def greedy(self, q: np.ndarray, current: np.ndarray) -> np.ndarray:
        """[`greedy_policy`][torch_mapirl.mdp.greedy_policy] of ``q``, keeping ``current`` on ties."""
        near = q >= q.max(1, keepdims=True) - self.threshold(q)
        return np.where(near[self.states, current], current, near.argmax(1))

    def improve(
        self, reward: np.ndarray, policy: np.ndarray, max_iterations: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, PermutedFactorization, int, bool]:
        """Howard's loop from ``policy``: ``(q, values, policy, factorization, iterations, converged)``."""
        for iteration in range(1, max_iterations + 1):
            factorization = self.ordering.factorize(policy)
            q, values = self.evaluate(reward, policy, factorization)
            improved = self.greedy(q, policy)
            if np.array_equal(improved, policy):
                return q, values, policy, factorization, iteration, True
            policy = improved
        return q, values, policy, factorization, max_iterations, False

    # ------------------------------------------------------------------ adjoint
    def owns(self, factorization) -> bool:
        """Whether ``factorization`` came from this loop's ordering (SuperLU in its order)."""
        return isinstance(factorization, PermutedFactorization) and factorization.ordering is self.ordering

    def adjoint(
        self, grad_q: np.ndarray, grad_values: np.ndarray | None, policy: np.ndarray, factorization, state_only: bool
    ) -> np.ndarray:
        r"""``Jᵀ(c, v)`` of one region, as ``Linearization.adjoint`` computes it for one cotangent.

        ``c ← c + v`` at ``(s, π(s))``, then ``c ← c + y`` there with ``(I − γT^π)ᵀ y = γTᵀc``;
        the reward gradient is ``c`` (summed over actions for a state-only reward).

        Args:
            grad_q: ``(S, A)`` cotangent of ``Q*`` (not modified).
            grad_values: ``(S,)`` cotangent of ``V*``, or ``None``.
            policy: ``(S,)`` the region's policy.
            factorization: The region's factorization (one this loop [`owns`][]).
            state_only: Whether the reward is ``(S,)``.
        """
        c = np.array(grad_q, dtype=np.float64)
        if grad_values is not None:
            c[self.states, policy] += grad_values
        rhs = (self.matrix_t @ torch.from_numpy(c.T.reshape(-1))).numpy() * self.discount
        y = factorization.inner._lu.solve(rhs[self.order_np], trans="N")[self.position_np]
        if not np.isfinite(y).all():
            _finite(torch.from_numpy(y), "sparse LU")
        c[self.states, policy] += y
        return c.sum(-1) if state_only else c


class TorchLoop:
    """The steps in torch, on any MDP, device, dtype and backend: the reference.

    Args:
        mdp: The MDP.
        backend: Linear-solve backend of the factorizations.
    """

    def __init__(self, mdp: TabularMDP, backend: str) -> None:
        self.mdp, self.backend = mdp, backend

    def improve(
        self, reward: CheckedReward, policy: Tensor, max_iterations: int
    ) -> tuple[PolicyValues, Tensor, Factorization, int, bool]:
        """Howard's loop from ``policy``: ``(evaluated, policy, factorization, iterations, converged)``."""
        mdp = self.mdp
        for iteration in range(1, max_iterations + 1):
            factorization = factorize_policy(mdp, policy, self.backend, validate=False)
            evaluated = factored_policy_values(mdp, reward, policy, factorization)
            improved = greedy_policy(evaluated.q, current=policy)
            if torch.equal(improved, policy):
                return evaluated, policy, factorization, iteration, True
            policy = improved
        return evaluated, policy, factorization, max_iterations, False

    def test(self, reward: CheckedReward, policy: Tensor, factorization) -> tuple[PolicyValues, float, float]:
        """``(evaluated, max(Q^π − V^π), tie threshold)``: the region holds the reward when the second ≤ the third."""
        evaluated = factored_policy_values(self.mdp, reward, policy, factorization)
        violation = float((evaluated.q - evaluated.values[:, None]).max())
        return evaluated, violation, tie_threshold_float(evaluated.q)

    def greedy(self, q: Tensor, current: Tensor) -> Tensor:
        """The greedy policy of ``q``, keeping ``current`` on ties."""
        return greedy_policy(q, current=current)


class NumpyPolicyLoop:
    """[`TorchLoop`][]'s interface over a [`NumpyLoop`][]: tensors in and out.

    Args:
        loop: The NumPy loop of the MDP.
    """

    def __init__(self, loop: NumpyLoop) -> None:
        self.loop = loop

    def improve(
        self, reward: CheckedReward, policy: Tensor, max_iterations: int
    ) -> tuple[PolicyValues, Tensor, Factorization, int, bool]:
        """As [`TorchLoop.improve`][], on NumPy views of the same buffers."""
        q, values, policy, factorization, iterations, converged = self.loop.improve(
            reward.tensor.detach().numpy(), policy.numpy(), max_iterations
        )
        return (
            PolicyValues(torch.from_numpy(q), torch.from_numpy(values)),
            torch.from_numpy(policy),
            factorization,
            iterations,
            converged,
        )

    def test(self, reward: CheckedReward, policy: Tensor, factorization) -> tuple[PolicyValues, float, float]:
        """As [`TorchLoop.test`][]."""
        q, values = self.loop.evaluate(reward.tensor.detach().numpy(), policy.numpy(), factorization)
        violation = float((q - values[:, None]).max())
        return PolicyValues(torch.from_numpy(q), torch.from_numpy(values)), violation, self.loop.threshold(q)

    def greedy(self, q: Tensor, current: Tensor) -> Tensor:
        """As [`TorchLoop.greedy`][]."""
        return torch.from_numpy(self.loop.greedy(q.numpy(), current.numpy()))


def policy_loop(mdp: TabularMDP, backend: str) -> TorchLoop | NumpyPolicyLoop:
    """The NumPy loop for sparse float64 CPU MDPs under SuperLU whose policies share a pattern, else torch's."""
    if mdp.is_sparse and mdp.device.type == "cpu" and mdp.dtype == torch.float64 and backend in ("auto", "sparse_lu"):
        ordering = shared_ordering(mdp)
        if ordering is not None:
            return NumpyPolicyLoop(NumpyLoop.of(mdp, ordering))
    return TorchLoop(mdp, backend)


def numpy_loop_for(mdp: TabularMDP, factorization: Factorization) -> NumpyLoop | None:
    """The float64 NumPy loop that made ``factorization``, or ``None`` (the adjoint's fast path asks)."""
    loop = mdp._numpy_loop
    return loop if loop is not None and mdp.dtype == torch.float64 and loop.owns(factorization) else None
