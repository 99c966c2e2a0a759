"""Policy iteration's inner steps behind one interface: on NumPy arrays where they apply, else in torch.

``improve_policy`` (Howard's loop) and the region test of
[`OptimalQ`][torch_mapirl.OptimalQ] run the same three steps over and over: evaluate a policy
with its factorization, compare ``Q^π`` with ``V^π`` against the tie threshold, take the
greedy step. [`policy_loop`][] gives the NumPy loop of ``mdp._numpy_loop`` for sparse float64
CPU MDPs whose policies share a pattern (bit-identical, several times cheaper per step on the
paper's sizes), and the torch loop, the reference, everywhere else.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.mdp._checks import CheckedReward
from torch_mapirl.mdp._linalg import Factorization
from torch_mapirl.mdp._numpy_loop import NumpyLoop
from torch_mapirl.mdp._policies import (
    PolicyValues,
    factored_policy_values,
    factorize_policy,
    greedy_policy,
    shared_ordering,
    tie_threshold_float,
)
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = ["policy_loop", "made_numpy_loop", "TorchLoop", "NumpyPolicyLoop"]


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
    """[`TorchLoop`][]'s interface over a ``NumpyLoop`` (``mdp._numpy_loop``): tensors in and out.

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
        plan = shared_ordering(mdp)
        if plan is not None:
            return NumpyPolicyLoop(NumpyLoop.of(mdp, plan))
    return TorchLoop(mdp, backend)


def made_numpy_loop(mdp: TabularMDP) -> NumpyLoop | None:
    """The float64 NumPy loop a solve on ``mdp`` has made, or ``None`` (the adjoint's fast path asks)."""
    if mdp.dtype != torch.float64:
        return None
    return NumpyLoop.made(mdp)
