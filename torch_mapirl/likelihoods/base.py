"""Shared base of the likelihood modules."""

from __future__ import annotations

import math
import numbers

from torch import Tensor, nn

from torch_mapirl.demonstrations import Demonstrations
from torch_mapirl.errors import ArgumentError, MDPTypeError
from torch_mapirl.mdp.tabular import TabularMDP
from torch_mapirl.solve import CacheInfo, OptimalQ

__all__ = ["Likelihood", "check_positive"]


def check_positive(value, name: str) -> float:
    """Return ``value`` as a float, or raise unless it is a finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ArgumentError(f"{name} must be a real number; got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ArgumentError(f"{name} must be a finite number > 0; got {value}")
    return value


class Likelihood(nn.Module):
    r"""``log P(X | R) = β f(X; R)`` up to a constant, as a module of the reward.

    Subclasses implement :meth:`forward`. Those that need ``Q*`` share one
    :class:`~torch_mapirl.OptimalQ` (and so one region cache) held as ``self.optimal_q``.

    Args:
        mdp: The MDP the demonstrations come from.
        demonstrations: The expert data ``X``.
        beta: β > 0, the confidence in the expert.
        optimal_q: An :class:`OptimalQ` to share; one is made when omitted and needed.
        cache_size: Regions kept by the made ``OptimalQ``.
        cache_mode: ``"cached"``, ``"warm"`` or ``"cold"`` for the made ``OptimalQ``.

    Raises:
        ArgumentError: β is not a finite positive number.
        DemonstrationError: A demonstrated state or action is outside the MDP.
    """

    uses_optimal_q = True

    def __init__(
        self,
        mdp: TabularMDP,
        demonstrations: Demonstrations,
        *,
        beta: float = 1.0,
        optimal_q: OptimalQ | None = None,
        cache_size: int = 64,
        cache_mode: str = "cached",
    ) -> None:
        super().__init__()
        if not isinstance(mdp, TabularMDP):
            raise MDPTypeError(f"mdp must be a TabularMDP; got {type(mdp).__name__}")
        if not isinstance(demonstrations, Demonstrations):
            raise ArgumentError(f"demonstrations must be Demonstrations; got {type(demonstrations).__name__}")
        demonstrations.check_mdp(mdp)
        self.mdp = mdp
        self.demonstrations = demonstrations
        self.beta = check_positive(beta, "beta")
        if optimal_q is not None and optimal_q.mdp is not mdp:
            raise ArgumentError("optimal_q was built for a different MDP")
        if self.uses_optimal_q:
            self.optimal_q = optimal_q if optimal_q is not None else OptimalQ(mdp, cache_size, mode=cache_mode)
        else:
            self.optimal_q = None

    def cache_info(self) -> CacheInfo | None:
        """The region-cache counters, or ``None`` for likelihoods that do not use ``Q*``."""
        return None if self.optimal_q is None else self.optimal_q.cache_info()

    def forward(self, reward: Tensor) -> Tensor:  # pragma: no cover - abstract
        """The log-likelihood: 0-dim for a reward ``(S,)``/``(S, A)``, ``(...)`` for a batch."""
        raise NotImplementedError

    def _apply(self, fn, recurse=True):
        # Moving the module moves its MDP and data with its buffers, and keeps the MDP shared
        # with its OptimalQ (moved by the recursion into submodules). The move is computed
        # first so that a refused dtype leaves everything where it was.
        shared = self.optimal_q is not None and self.optimal_q.mdp is self.mdp
        moved = self.mdp.moved_by(fn)
        super()._apply(fn, recurse)
        if shared:
            moved = self.optimal_q.mdp
        if moved.device != self.mdp.device:
            self.demonstrations = self.demonstrations.to(moved.device)
        self.mdp = moved
        return self

    def extra_repr(self) -> str:
        """β and the number of trajectories."""
        return f"beta={self.beta}, trajectories={len(self.demonstrations)}"


def state_action(reward: Tensor, num_actions: int, state_only: bool) -> Tensor:
    """Broadcast a state reward ``(..., S)`` to ``(..., S, A)``."""
    return reward[..., None].expand(*reward.shape, num_actions) if state_only else reward
