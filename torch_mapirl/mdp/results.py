"""The result objects of the exact and the soft solvers."""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp.linalg import Factorization

__all__ = ["SolveResult", "SoftSolveResult"]


@dataclass(frozen=True)
class SolveResult:
    """Optimal (or evaluated) values of an MDP under one reward or a batch of rewards.

    Attributes:
        q: ``(..., S, A)`` action values.
        values: ``(..., S)`` state values.
        policy: ``(..., S)`` int64 greedy policy with deterministic tie-breaking.
        iterations: Sweeps (value iteration) or improvement steps (policy iteration); the
            maximum over the batch.
        converged: Whether every batch element met its stopping rule.
        factorizations: For policy iteration, the factorization of ``I − γT^π`` of the returned
            policy, one per batch element in row-major order; empty for value iteration.
    """

    q: Tensor
    values: Tensor
    policy: Tensor
    iterations: int
    converged: bool
    factorizations: tuple[Factorization, ...] = field(default=(), repr=False)

    @property
    def factorization(self) -> Factorization:
        """The single factorization of an unbatched policy-iteration result.

        Raises:
            ArgumentError: The result holds a batch, or none (value iteration).
        """
        if len(self.factorizations) != 1:
            raise ArgumentError(
                f"this result holds {len(self.factorizations)} factorizations; "
                "use .factorizations for a batch (value iteration keeps none)"
            )
        return self.factorizations[0]


@dataclass(frozen=True)
class SoftSolveResult:
    r"""Soft (maximum-entropy) values.

    For a finite horizon ``H`` a time axis is inserted before the state axis: ``q[..., t, :, :]``
    is ``Q_t`` for ``t = 0..H−1`` (with ``V_H = 0``). For the infinite horizon there is none.

    Attributes:
        q: ``(..., [H,] S, A)`` soft action values.
        values: ``(..., [H,] S)`` soft state values ``τ·logsumexp_a Q/τ``.
        log_policy: ``(..., [H,] S, A)`` log of the soft-optimal policy ``(Q − V)/τ``.
        iterations: Backward steps (finite), sweeps or Newton steps (infinite).
        converged: Whether the stopping rule was met (always true for a finite horizon).
    """

    q: Tensor
    values: Tensor
    log_policy: Tensor
    iterations: int
    converged: bool
