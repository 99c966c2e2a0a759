r"""The linear maps of ``Q*`` inside optimality regions, as autograd Functions of any order.

Inside the optimality region of a policy π, ``Q*`` is linear in the reward:
``V = (I − γT^π)^{-1} R^π`` and ``Q = R + γTV``. Call that map ``J`` (``R ↦ (Q, V)``). Its
transpose ``Jᵀ`` is the adjoint gradient of Theorem 3: for cotangents ``(c, v)`` of ``(Q, V)``,
``c ← c + v`` on the policy's actions, ``y = (I − γT^π)^{-T}(γ Tᵀ c)`` and
``∂L/∂R = c + (E^π)ᵀ y`` — one transposed solve. ``J`` itself is one plain solve with the same
factorization.

[`Tangent`][] (``u ↦ J u``) and [`Adjoint`][] (``(c, v) ↦ Jᵀ(c, v)``) are each other's
backward (and forward-mode) derivative, so gradients of gradients, Hessians and
Hessian-vector products through ``Q*`` cost one solve per direction with the region's cached
factorization, and never re-solve the MDP. Both accept extra leading dims before the reward's
batch (several directions at once, as ``torch.func.vmap`` and full Hessians need) and solve
them as one multi-right-hand-side system per region.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.mdp import Factorization, TabularMDP, numpy_loop_for

__all__ = ["Linearization", "Tangent", "Adjoint"]


@dataclass(frozen=True)
class Linearization:
    """``J`` around one batch of rewards: the MDP and, per batch element, its region.

    Attributes:
        mdp: The MDP.
        policies: ``(count, S)`` int64 optimal policy of each batch element.
        factorizations: One factorization of ``I − γT^π`` per batch element.
        batch: The rewards' batch shape (``count = prod(batch)``).
        state_only: Whether the rewards are ``(..., S)`` rather than ``(..., S, A)``.
        reward_dtype: The rewards' dtype (gradients are returned in it).
        vmap_levels: The ``torch.func.vmap`` levels (see `vmap_level`) whose dims are the first
            ``len(vmap_levels)`` batch dims, outermost first: rewards vmapped into ``Q*``. Cotangents
            and directions batched at one of these levels carry the batch there; at any other level
            (a ``jacrev``'s basis, a ``vmap`` over directions) their dim is an extra leading dim.
    """

    mdp: TabularMDP
    policies: Tensor
    factorizations: Sequence[Factorization]
    batch: torch.Size
    state_only: bool
    reward_dtype: torch.dtype
    vmap_levels: Sequence = ()

    @property
    def reward_tail(self) -> tuple[int, ...]:
        """``(S,)`` or ``(S, A)``."""
        S, A = self.mdp.num_states, self.mdp.num_actions
        return (S,) if self.state_only else (S, A)

    def _extra(self, tensor: Tensor, tail: int) -> torch.Size:
        """Leading dims of ``tensor`` before the batch and the ``tail`` trailing dims."""
        return tensor.shape[: tensor.dim() - len(self.batch) - tail]

    def tangent(self, direction: Tensor) -> tuple[Tensor, Tensor]:
        """``J u``: the change of ``(Q*, V*)`` along a reward direction ``u``.

        Args:
            direction: ``(*extra, *batch, S)`` or ``(*extra, *batch, S, A)``, as the rewards.

        Returns:
            ``(dq, dv)`` of shapes ``(*extra, *batch, S, A)`` and ``(*extra, *batch, S)`` in the
            MDP's dtype.
        """
        mdp = self.mdp
        S, A = mdp.num_states, mdp.num_actions
        extra = self._extra(direction, len(self.reward_tail))
        loop = self._numpy_loop((direction,))
        if loop is not None and direction.numel() == math.prod(self.reward_tail):  # one region, one direction
            dq, dv = loop.evaluate(
                direction.detach().to(mdp.dtype).reshape(self.reward_tail).numpy(),
                self.policies[0].numpy(),
                self.factorizations[0],
            )  # J u = Q^π(u)
            return torch.from_numpy(dq).reshape(*extra, *self.batch, S, A), torch.from_numpy(dv).reshape(
                *extra, *self.batch, S
            )
        u = direction.to(mdp.dtype).reshape(-1, len(self.factorizations), *self.reward_tail)
        u = u[..., None].expand(*u.shape, A) if self.state_only else u  # (k, count, S, A)
        states = torch.arange(S, device=mdp.device)
        dqs, dvs = [], []
        for index, factorization in enumerate(self.factorizations):
            u_sa = u[:, index]
            u_pi = u_sa[:, states, self.policies[index]]  # (k, S)
            if u.shape[0] == 1:  # one direction: the vector path, exactly as policy iteration's
                dv = factorization.solve(u_pi[0])[None]
            else:
                dv = factorization.solve(u_pi.t().contiguous()).t()
            dqs.append(u_sa + mdp.expected_next(dv[0] if u.shape[0] == 1 else dv).mul(mdp.discount))
            dvs.append(dv)
        dq = torch.stack(dqs, 1).reshape(*extra, *self.batch, S, A)
        dv = torch.stack(dvs, 1).reshape(*extra, *self.batch, S)
        return dq, dv

    def adjoint(self, grad_q: Tensor | None, grad_values: Tensor | None) -> Tensor:
        """``Jᵀ(c, v)``: the reward gradient of a loss with cotangents ``c = ∂L/∂Q``, ``v = ∂L/∂V``.

        Args:
            grad_q: ``(*extra, *batch, S, A)`` or ``None`` (zero).
            grad_values: ``(*extra, *batch, S)`` or ``None`` (zero).

        Returns:
            ``(*extra, *batch, S)`` or ``(*extra, *batch, S, A)`` in the rewards' dtype.
        """
        mdp = self.mdp
        S, A = mdp.num_states, mdp.num_actions
        count = len(self.factorizations)
        fast = self._numpy_adjoint(grad_q, grad_values)  # one region, one cotangent: NumPy
        if fast is not None:
            return fast
        if grad_q is not None:
            extra = self._extra(grad_q, 2)
            c_all = grad_q.to(mdp.dtype).reshape(-1, count, S, A).clone()
        else:
            extra = self._extra(grad_values, 1)
            k = int(torch.Size(extra).numel())
            c_all = torch.zeros(k, count, S, A, dtype=mdp.dtype, device=mdp.device)
        v_all = None if grad_values is None else grad_values.to(mdp.dtype).reshape(-1, count, S)
        states = torch.arange(S, device=mdp.device)
        for index, factorization in enumerate(self.factorizations):
            c = c_all[:, index]  # (k, S, A), a view: the updates below land in c_all
            policy = self.policies[index]
            if v_all is not None:  # V(s) = Q(s, π(s)), so its cotangent joins c there
                c[:, states, policy] += v_all[:, index]
            if c.shape[0] == 1:  # one cotangent: the vector path of the first-order backward
                rhs = mdp.expected_previous(c[0]).mul_(mdp.discount)
                y = factorization.solve(rhs, transpose=True)[None]
            else:
                rhs = mdp.expected_previous(c).mul_(mdp.discount)  # (k, S)
                y = factorization.solve(rhs.t().contiguous(), transpose=True).t()
            c[:, states, policy] += y
        grad = c_all.sum(-1) if self.state_only else c_all
        return grad.reshape(*extra, *self.batch, *self.reward_tail).to(self.reward_dtype)

    def _numpy_loop(self, tensors: tuple[Tensor, ...]):
        """The NumPy loop that made the one region's factorization, for plain CPU ``tensors``; else ``None``.

        Not under autograd (a derivative of this map is asked for) or a ``torch.func`` transform.
        """
        if len(self.factorizations) != 1 or any(_traced(t) for t in tensors):
            return None
        return numpy_loop_for(self.mdp, self.factorizations[0])

    def _numpy_adjoint(self, grad_q: Tensor | None, grad_values: Tensor | None) -> Tensor | None:
        """[`adjoint`][] of one region and one cotangent on NumPy arrays (by the loop that factored it)."""
        if grad_q is None:
            return None
        loop = self._numpy_loop((grad_q,) if grad_values is None else (grad_q, grad_values))
        S, A = self.mdp.num_states, self.mdp.num_actions
        if loop is None or grad_q.numel() != S * A:
            return None  # several cotangents: the torch path
        values = None if grad_values is None else grad_values.detach().to(torch.float64).reshape(S).numpy()
        grad = loop.adjoint(
            grad_q.detach().to(torch.float64).reshape(S, A).numpy(),
            values,
            self.policies[0].numpy(),
            self.factorizations[0],
            self.state_only,
        )
        extra = self._extra(grad_q, 2)
        return torch.from_numpy(grad).reshape(*extra, *self.batch, *self.reward_tail).to(self.reward_dtype)


def _traced(tensor: Tensor) -> bool:
    """Whether ``tensor`` is seen by autograd or a ``torch.func`` transform (it has no plain NumPy view)."""
    return (
        tensor.requires_grad or tensor.device.type != "cpu" or torch._C._functorch.is_functorch_wrapped_tensor(tensor)
    )


class Tangent(torch.autograd.Function):
    """``u ↦ J u`` with backward ``Jᵀ`` ([`Adjoint`][]) and forward derivative ``J`` itself."""

    @staticmethod
    def forward(direction: Tensor, linearization: Linearization) -> tuple[Tensor, Tensor]:
        """``(dq, dv) = J u`` (see [`Linearization.tangent`][])."""
        return linearization.tangent(direction)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        """Keep the linearization; ``J`` does not depend on its input."""
        ctx.linearization = inputs[1]

    @staticmethod
    def backward(ctx, grad_q: Tensor, grad_values: Tensor):
        """``Jᵀ`` of the cotangents, itself differentiable."""
        return Adjoint.apply(grad_q, grad_values, ctx.linearization), None

    @staticmethod
    def jvp(ctx, direction_tangent: Tensor, _):
        """``J`` is linear: its forward derivative is ``J`` of the tangent."""
        return Tangent.apply(direction_tangent, ctx.linearization)

    @staticmethod
    def vmap(info, in_dims, direction: Tensor, linearization: Linearization):
        """Directions batched under ``torch.func.vmap`` are extra leading dims."""
        if in_dims[0] is None:
            return Tangent.apply(direction, linearization), (None, None)
        place = _Placement(linearization, info.batch_size)
        dq, dv = Tangent.apply(place.input(direction, in_dims[0], len(linearization.reward_tail)), linearization)
        return (dq, dv), (place.output(dq, 2), place.output(dv, 1))


class Adjoint(torch.autograd.Function):
    """``(c, v) ↦ Jᵀ(c, v)`` with backward ``J`` ([`Tangent`][]) and forward derivative ``Jᵀ``."""

    @staticmethod
    def forward(grad_q: Tensor | None, grad_values: Tensor | None, linearization: Linearization) -> Tensor:
        """The reward gradient (see [`Linearization.adjoint`][])."""
        return linearization.adjoint(grad_q, grad_values)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        """Keep the linearization and which cotangents were given."""
        grad_q, grad_values, ctx.linearization = inputs
        ctx.given = (grad_q is not None, grad_values is not None)

    @staticmethod
    def backward(ctx, grad_reward: Tensor):
        """``J`` of the reward cotangent, itself differentiable."""
        dq, dv = Tangent.apply(grad_reward, ctx.linearization)
        return (dq if ctx.given[0] else None), (dv if ctx.given[1] else None), None

    @staticmethod
    def jvp(ctx, grad_q_tangent, grad_values_tangent, _):
        """``Jᵀ`` is linear: its forward derivative is ``Jᵀ`` of the tangents."""
        return Adjoint.apply(grad_q_tangent, grad_values_tangent, ctx.linearization)

    @staticmethod
    def vmap(info, in_dims, grad_q, grad_values, linearization: Linearization):
        """Cotangents batched under ``torch.func.vmap`` are extra leading dims."""
        place = _Placement(linearization, info.batch_size)
        grad_q = place.input(grad_q, in_dims[0], 2)
        grad_values = place.input(grad_values, in_dims[1], 1)
        grad = Adjoint.apply(grad_q, grad_values, linearization)
        return grad, place.output(grad, len(linearization.reward_tail))


def vmap_level():
    """An id of the ``torch.func.vmap`` level whose rule is running: the level just below it.

    Inside a custom Function's ``vmap`` rule, torch has already stepped down one level, so the
    level it reports identifies the rule's own level, the same in forward and in backward.
    """
    return torch._C._functorch.maybe_current_level()


class _Placement:
    """Where a vmap rule puts its dim in the ``(*extra, *batch, *tail)`` layout of `Linearization`.

    At a level the rewards were vmapped at, the dim is a batch dim and goes to its batch position;
    at any other level it is an extra leading dim and goes first.
    """

    def __init__(self, linearization: Linearization, size: int) -> None:
        self.size, self.batch = size, len(linearization.batch)
        level = vmap_level()
        levels = list(linearization.vmap_levels)
        # batch dims of this level and of the levels inside it are explicit here; outer ones are not
        self.present = self.batch - levels.index(level) if level in levels else None

    def input(self, tensor: Tensor | None, dim: int | None, tail: int) -> Tensor | None:
        """``tensor`` with this level's dim in place (broadcast to the batch size when unbatched)."""
        if tensor is None:
            return None
        if dim is None:
            tensor, dim = tensor.unsqueeze(0).expand(self.size, *tensor.shape), 0
        if self.present is None:
            return tensor.movedim(dim, 0)
        return tensor.movedim(dim, tensor.dim() - tail - self.present)

    def output(self, tensor: Tensor, tail: int) -> int:
        """The dim of this level in an output with ``tail`` trailing dims."""
        return 0 if self.present is None else tensor.dim() - tail - self.present
