"""Shared base of the likelihood modules."""

from __future__ import annotations

import sys

import torch
from torch import Tensor, nn

from torch_mapirl._arguments import as_tensor, check_positive
from torch_mapirl._checking import validating
from torch_mapirl.data import Demonstrations
from torch_mapirl.errors import ArgumentError, MDPTypeError, NonFiniteError
from torch_mapirl.mdp import TabularMDP, check_reward
from torch_mapirl.qstar import DEFAULT_CACHE_BYTES, CacheInfo, OptimalQ

__all__ = ["value_and_gradient_of_q", "mass_difference", "through_action_values", "AGGREGATES"]

#: How a likelihood aggregates its data: ``"sum"`` over the demonstrations (the log likelihood
#: of all of them, which grows with the data) or ``"mean"`` per trajectory.
AGGREGATES = ("sum", "mean")


class Likelihood(nn.Module):
    r"""``log P(X | R) = β f(X; R)`` up to a constant, as a module of the reward.

    Subclasses implement [`forward`][]. Those that need ``Q*`` share one
    [`OptimalQ`][torch_mapirl.OptimalQ] (and so one region cache) held as ``self.optimal_q``.

    Args:
        mdp: The MDP the demonstrations come from.
        demonstrations: The expert data ``X``.
        beta: β > 0, the confidence in the expert.
        optimal_q: An [`OptimalQ`][] to share; one is made when omitted and needed.
        cache_size: Regions kept by the made ``OptimalQ``.
        cache_bytes: Memory budget of its factorizations (bytes; ``None``: no limit).
        cache_mode: ``"cached"``, ``"warm"`` or ``"cold"`` for the made ``OptimalQ``.
        aggregate: ``"sum"`` (default): the log likelihood of all the demonstrations, a sum over
            them, so doubling the data doubles it and the posterior concentrates like 1/√N;
            ``"mean"``: the formula's own normalization — per trajectory for f_E, f_V and f_G
            (their empirical statistics are per-trajectory means), per demonstrated step for
            f_J (its visitation), and f_B's sum divided by the M trajectories. The paper's
            Table 2 hyperparameters were tuned with ``"mean"`` for f_E, f_J, f_V and f_G.

    Raises:
        ArgumentError: β is not a finite positive number, or ``aggregate`` is not one of
            `AGGREGATES`.
        DemonstrationError: A demonstrated state or action is outside the MDP.
    """

    uses_optimal_q = True
    #: How the subclass's formula aggregates the data by itself: ``"sum"`` (f_B: counts) or
    #: ``"mean"`` (f_E, f_J, f_V, f_G: per-trajectory empirical statistics).
    native_aggregate = "mean"
    #: Whether a flat prior can have a unique maximum: false for likelihoods unchanged (f_G) or
    #: scaled (f_V) when the reward is scaled, which [`fit_map`][torch_mapirl.fit_map] then refuses.
    identified_without_prior = True

    def __init__(
        self,
        mdp: TabularMDP,
        demonstrations: Demonstrations,
        *,
        beta: float = 1.0,
        optimal_q: OptimalQ | None = None,
        cache_size: int = 64,
        cache_mode: str = "cached",
        cache_bytes: int | None = DEFAULT_CACHE_BYTES,
        aggregate: str = "sum",
    ) -> None:
        super().__init__()
        if aggregate not in AGGREGATES:
            raise ArgumentError(f"aggregate must be one of {AGGREGATES}; got {aggregate!r}")
        self.register_forward_pre_hook(_tensors_from_numpy)
        self.register_forward_hook(_refuse_overflow)
        if not isinstance(mdp, TabularMDP):
            raise MDPTypeError(f"mdp must be a TabularMDP; got {type(mdp).__name__}")
        if not isinstance(demonstrations, Demonstrations):
            raise ArgumentError(f"demonstrations must be Demonstrations; got {type(demonstrations).__name__}")
        demonstrations.check_mdp(mdp)
        self.mdp = mdp
        self.demonstrations = demonstrations
        self.beta = check_positive(beta, "beta")
        self.aggregate = aggregate
        if optimal_q is not None and optimal_q.mdp is not mdp:
            raise ArgumentError("optimal_q was built for a different MDP")
        if self.uses_optimal_q:
            self.optimal_q = (
                optimal_q
                if optimal_q is not None
                else OptimalQ(mdp, cache_size, mode=cache_mode, cache_bytes=cache_bytes)
            )
        else:
            self.optimal_q = None

    @property
    def data_scale(self) -> float:
        """The factor from the subclass's own formula to ``aggregate``: M, 1 or 1/M (M trajectories)."""
        if self.aggregate == self.native_aggregate:
            return 1.0
        count = self.data_count()
        return float(count) if self.aggregate == "sum" else 1.0 / count

    def data_count(self) -> int:
        """How many data the formula's own normalization averages over: the trajectories M."""
        return len(self.demonstrations)

    def cache_info(self) -> CacheInfo | None:
        """The region-cache counters, or ``None`` for likelihoods that do not use ``Q*``."""
        return None if self.optimal_q is None else self.optimal_q.cache_info()

    def forward(self, reward: Tensor) -> Tensor:  # pragma: no cover - abstract
        """The log-likelihood: 0-dim for a reward ``(S,)``/``(S, A)``, ``(...)`` for a batch."""
        raise NotImplementedError(f"{type(self).__name__} must implement forward(reward)")

    def value_and_gradient(
        self, reward: Tensor, *, gradient: bool = True, check: bool = True
    ) -> tuple[Tensor, Tensor | None]:
        """The log-likelihood of one reward and its gradient ``∂L/∂R``, without keeping a graph.

        The library's likelihoods write the gradient out from their one solve (the cotangents of
        ``Q*`` and ``V*`` back through the adjoint of Theorem 3, one transposed solve); this
        default, for a likelihood of the user's own, differentiates [`forward`][] by autograd.

        Args:
            reward: One reward ``(S,)`` or ``(S, A)``.
            gradient: ``False``: the value alone (the gradient is ``None``; no adjoint solve).
            check: ``False`` when the caller built ``reward`` as one finite tensor of the MDP's
                shape and dtype (a reward model's map of a finite θ).

        Returns:
            ``(value, gradient)``: 0-dim, and shaped like ``reward`` (or ``None``).
        """
        reward, _ = self.one_reward(reward, check)
        if not gradient:
            with torch.no_grad():
                return self(reward), None
        with torch.enable_grad():
            leaf = reward.detach().requires_grad_(True)
            value = self(leaf)
            grad = torch.autograd.grad(value, leaf, allow_unused=True)[0] if value.requires_grad else None
        return value.detach(), torch.zeros_like(leaf) if grad is None else grad

    def one_reward(self, reward: Tensor, check: bool = True) -> tuple[Tensor, bool]:
        """``reward`` as one detached ``(S,)`` or ``(S, A)`` tensor of the MDP's dtype, and whether it is per state.

        Raises:
            ArgumentError: ``reward`` is a batch (with ``check``).
        """
        if not check:
            return reward.detach(), reward.dim() == 1
        checked = check_reward(self.mdp, as_tensor(reward).detach())
        if checked.batch != torch.Size():
            raise ArgumentError(
                f"value_and_gradient takes one reward (S,) or (S, A); got a batch of shape {tuple(checked.batch)}"
            )
        return checked.tensor, checked.state_only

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
        """β, the number of trajectories and the aggregation."""
        return f"beta={self.beta}, trajectories={len(self.demonstrations)}, aggregate={self.aggregate!r}"


def _tensors_from_numpy(module: nn.Module, args: tuple) -> tuple:
    """Forward pre-hook: NumPy rewards become tensors, as at every other entry point."""
    return tuple(as_tensor(arg) for arg in args)


def _refuse_overflow(module: Likelihood, args: tuple, output):
    """Forward hook: a finite reward must give a finite log-likelihood, or float64 overflowed.

    (The reward itself is checked by the solvers; a NaN or infinite value here comes from
    β·Q* or a slack power overflowing, e.g. β = 1e308.) Skipped under ``torch.func``
    transforms, where a tensor's truth value cannot be read.
    """
    if not validating():  # the per-call checks are off (torch_mapirl.validate_args)
        return None
    try:
        finite = bool(torch.isfinite(output).all())
    except RuntimeError:  # a functorch-batched tensor: no data-dependent check possible
        return None
    if not finite:
        reward = args[0] if args else None
        largest = float(reward.detach().abs().max()) if isinstance(reward, Tensor) and reward.numel() else float("nan")
        values = output.detach().flatten()
        raise NonFiniteError(
            f"{type(module).__name__} is {values[~torch.isfinite(values)][0].item()} "
            f"for a finite reward (max |reward| = {largest:.6g}, {module.extra_repr()}): a term overflowed "
            "the dtype (try a smaller beta or a reward of smaller scale) or the computation produced NaN"
        )
    return None


#: The forward hooks every likelihood registers on itself (the evaluation knows what they do).
LIBRARY_HOOKS = (_tensors_from_numpy, _refuse_overflow)


def state_action(reward: Tensor, num_actions: int, state_only: bool) -> Tensor:
    """Broadcast a state reward ``(..., S)`` to ``(..., S, A)``."""
    return reward[..., None].expand(*reward.shape, num_actions) if state_only else reward


def mass_difference(data_mass: float, model_mass: float) -> float:
    """``data_mass − model_mass``, with differences within their rounding read as zero.

    Both are sums of discount powers (the demonstrations' discounted occupancy and the
    model's horizon), computed in different orders: equal masses come out a few ulps apart,
    and that residue times a reward offset of 1e8 would be a visible error.
    """
    difference = data_mass - model_mass
    resolution = 64 * sys.float_info.epsilon * max(abs(data_mass), abs(model_mass))
    return 0.0 if abs(difference) <= resolution else difference


def value_and_gradient_of_q(
    self: Likelihood, reward: Tensor, *, gradient: bool = True, check: bool = True
) -> tuple[Tensor, Tensor | None]:
    """``L`` and ``∂L/∂R = Jᵀ c``, ``c = ∂L/∂Q*`` from the likelihood's own ``_of_q`` formula, in one pass.

    One solve, the formula, one transposed solve ([`through_action_values`][]). A likelihood of
    ``Q*`` alone states it as ``value_and_gradient = value_and_gradient_of_q`` in its own class
    body (where the evaluation dispatcher looks); see
    [`Likelihood.value_and_gradient`][torch_mapirl.likelihoods.Likelihood.value_and_gradient] for the arguments.
    """
    return through_action_values(self, reward, gradient, check, self._of_q)


def through_action_values(likelihood: Likelihood, reward: Tensor, gradient: bool, check: bool, of_q) -> tuple:
    """The closed form of a likelihood of ``Q*`` alone: one solve, ``of_q``, one transposed solve.

    Args:
        likelihood: A likelihood invariant to a constant added to the reward (``Q*``'s solver
            centres the reward, once).
        reward: One reward ``(S,)`` or ``(S, A)``.
        gradient: Whether the gradient is wanted.
        check: Whether ``reward`` must be checked.
        of_q: ``(q, gradient) ↦ (L, ∂L/∂Q* or None)``, the likelihood's formula in ``Q*``.

    Returns:
        ``(L, ∂L/∂R = Jᵀ ∂L/∂Q*)`` (the gradient ``None`` without ``gradient``).
    """
    reward, _ = likelihood.one_reward(reward, check)
    solution = likelihood.optimal_q.solve(reward, check=False)
    value, grad_q = of_q(solution.q, gradient)
    return value, solution.linearization().adjoint(grad_q, None) if gradient else None
