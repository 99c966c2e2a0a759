r"""Policy iteration's inner loop on NumPy arrays, for sparse float64 MDPs on the CPU.

Profiled at the paper's sizes (144–1024 states), one evaluation of a log posterior spent most
of its time not in SuperLU but in the loop around it: a factorization, a solve, ``Q = R + γTV``,
a tie threshold and a greedy step per policy-iteration step, each a handful of torch ops of a
few microseconds of dispatch on arrays of a few hundred entries. This loop does the same
arithmetic on the NumPy views of the same buffers, where an op costs about a microsecond:

* the policy's rows of the pre-permuted system are gathered and handed to SuperLU directly
  (``SparseLU.from_canonical``: they are canonical already, which ``splu`` would check again);
* ``T V`` stays torch's CSR mat-vec (a zero-copy view each way), so ``Q`` has the same bits as
  ``q_of_checked``; every other step is an elementwise op or a reduction whose result does not
  depend on the order of summation, so the loop returns bit for bit what the torch loop
  returns (tested), and the torch loop stays the reference.

It applies where the shared-ordering plan of [`factorize_policy`][torch_mapirl.mdp.factorize_policy]
applies (the policies' systems share one pattern), which is the gridworlds' and the toy-text
envs' case; anywhere else the torch loop runs.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.mdp._checks import tie_rtol
from torch_mapirl.mdp._factorization import _finite
from torch_mapirl.mdp._sparse_lu import PermutedFactorization, SparseLU

__all__ = ["NumpyLoop"]

_LOOP_KEY = "numpy_policy_loop"
# How many units of rounding of the largest value a difference must exceed to count (as tie_threshold).
_RESOLUTION = 16 * float(np.finfo(np.float64).eps)


class NumpyLoop:
    """Factor, evaluate and improve deterministic policies of one MDP on NumPy arrays.

    Built by [`of`][] from the MDP's shared-ordering plan and kept in ``mdp.cache``. Its
    [`factorize`][] works in any dtype; [`evaluate`][], [`greedy`][] and [`improve`][] need
    float64, since the tie threshold is computed in Python floats (``mdp._loops.policy_loop``
    hands the loop out only then).

    Args:
        mdp: A sparse float64 CPU MDP.
        plan: ``(permuted_system_rows, order, position)`` of ``factorize_policy``'s plan.
    """

    def __init__(self, mdp, plan: tuple[Tensor, Tensor, Tensor]) -> None:
        permuted, order, position = plan
        self.num_states, self.num_actions, self.discount = mdp.num_states, mdp.num_actions, mdp.discount
        self.matrix = mdp._matrix  # (A·S, S) CSR: torch's mat-vec keeps Q's bits those of q_of_checked
        self.matrix_t = mdp.transition_matrix_t
        self.crow = permuted.crow_indices().numpy().astype(np.int64)
        self.col = permuted.col_indices().numpy().astype(np.intc)
        self.values = permuted.values().numpy()
        self.order, self.position = order, position
        self.order_np, self.position_np = order.numpy(), position.numpy()
        self.states = np.arange(self.num_states)
        self.rtol = tie_rtol(mdp.dtype)

    @classmethod
    def of(cls, mdp, plan: tuple[Tensor, Tensor, Tensor]) -> NumpyLoop:
        """The loop of ``mdp`` for its shared-ordering ``plan``, made once and kept in ``mdp.cache``."""
        loop = mdp.cache.get(_LOOP_KEY)
        if loop is None or loop.order is not plan[1]:
            loop = mdp.cache[_LOOP_KEY] = cls(mdp, plan)
        return loop

    @staticmethod
    def made(mdp) -> NumpyLoop | None:
        """The loop [`of`][] has made for ``mdp``, or ``None``."""
        return mdp.cache.get(_LOOP_KEY)

    # ------------------------------------------------------------------ factors
    def factorize(self, policy: np.ndarray) -> PermutedFactorization:
        """SuperLU of ``I − γT^π`` in the plan's order; row ``i`` is row ``π(order[i])·S + i``."""
        S, crow = self.num_states, self.crow
        rows = policy[self.order_np] * S + self.states
        starts = crow[rows]
        counts = crow[rows + 1] - starts
        out_crow = np.zeros(S + 1, dtype=np.intc)
        np.cumsum(counts, out=out_crow[1:])
        position = np.arange(int(out_crow[-1])) + np.repeat(starts - out_crow[:-1], counts)
        inner = SparseLU.from_canonical(out_crow, self.col[position], self.values[position])
        return PermutedFactorization(inner, self.order, self.position)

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
            factorization = self.factorize(policy)
            q, values = self.evaluate(reward, policy, factorization)
            improved = self.greedy(q, policy)
            if np.array_equal(improved, policy):
                return q, values, policy, factorization, iteration, True
            policy = improved
        return q, values, policy, factorization, max_iterations, False

    # ------------------------------------------------------------------ adjoint
    def owns(self, factorization) -> bool:
        """Whether ``factorization`` came from [`factorize`][] (SuperLU in this loop's order)."""
        return (
            isinstance(factorization, PermutedFactorization)
            and factorization.order is self.order
            and isinstance(factorization.inner, SparseLU)
        )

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
