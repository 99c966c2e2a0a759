r"""The tabular MDP ``<S, A, T, γ, α>`` with optional reward features (docs/math.md, Shapes and conventions).

Transitions are stored once, as the action-major matrix ``T`` of shape ``(S·A, S)`` with
``T[a·S + s, s'] = P(s' | s, a)`` (docs/math.md, Shapes and conventions), either dense or as an int32
CSR matrix. Every product the solvers need (``T V``, ``Tᵀ d``, ``T^π``) goes through that one
matrix, so dense and sparse MDPs share all the code above this file.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl._arguments import as_tensor
from torch_mapirl.errors import MDPTypeError, MDPValidationError
from torch_mapirl.mdp import _csr as csr
from torch_mapirl.mdp._validation import (
    check_discount,
    check_initial,
    move_tensor,
    validated_features,
    validated_transition_matrix,
)

__all__ = ["TabularMDP"]


class TabularMDP:
    r"""A finite MDP with an exact transition model, validated on construction.

    Args:
        transitions (Tensor): Either a dense tensor ``(S, A, S)`` with
            ``transitions[s, a, s'] = P(s' | s, a)``; a sparse COO tensor of the same shape; or
            a sparse CSR matrix ``(S·A, S)`` whose row ``a·S + s`` is ``P(· | s, a)``
            (action-major; docs/math.md, Shapes and conventions). float32 or float64; the MDP takes
            this dtype and device.
        discount (float): γ in [0, 1).
        initial (Tensor | None): Initial-state distribution α, shape ``(S,)``. ``None`` means uniform.
        features (Tensor | None): Optional reward features: ``(S, K)`` state features or ``(S, A, K)``
            state-action features, dense or sparse (COO or CSR for ``(S, K)``, COO for
            ``(S, A, K)``). Integer or boolean indicators are cast to the MDP's dtype.
            Partition features such as grid blocks should stay sparse.

    Raises:
        MDPTypeError: A component has an unsupported type or dtype.
        MDPValidationError: A component breaks a rule; the message names the argument, the rule
            and the first offending index, e.g. ``transitions[3, 1, :] sums to 1.1, expected 1``.

    Example:
        >>> T = torch.tensor([[[1.0, 0.0], [0.0, 1.0]], [[0.5, 0.5], [0.0, 1.0]]])
        >>> mdp = TabularMDP(T.double(), discount=0.9, initial=None)
        >>> mdp.num_states, mdp.num_actions
        (2, 2)
    """

    def __init__(self, transitions, discount, initial=None, features=None) -> None:
        matrix, num_states, num_actions = validated_transition_matrix(transitions)
        self._matrix = matrix
        self._matrix_t: Tensor | None = None
        self._system_rows: Tensor | None = None
        self._forget_derived()
        self.num_states = num_states
        self.num_actions = num_actions
        self.discount = check_discount(discount)
        self.initial = check_initial(initial, num_states, matrix.dtype, matrix.device)
        self._features, self._feature_kind = validated_features(
            features, num_states, num_actions, matrix.dtype, matrix.device
        )
        self._features_t = _csr_transpose(self._features)

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def _from_parts(cls, matrix, num_states, num_actions, discount, initial, features, kind):
        """Assemble an MDP from components that are already valid (used by [`to`][])."""
        mdp = cls.__new__(cls)
        mdp._matrix, mdp._matrix_t, mdp._system_rows = matrix, None, None
        mdp._forget_derived()
        mdp.num_states, mdp.num_actions, mdp.discount = num_states, num_actions, discount
        mdp.initial, mdp._features, mdp._feature_kind = initial, features, kind
        mdp._features_t = _csr_transpose(features)
        return mdp

    def _forget_derived(self) -> None:
        # What the solvers derive from the model once and keep here (a copy made by `to` starts
        # without them): the sparse-LU order every policy shares (`_policies.shared_ordering`;
        # known to be None when the patterns differ) and the NumPy loop built on it (`_loops`).
        self._shared_ordering, self._shared_ordering_known = None, False
        self._numpy_loop = None

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> TabularMDP:
        """Return a copy on ``device`` and/or in ``dtype`` (float32 or float64); ``to(dtype)`` as for a tensor."""
        if isinstance(device, torch.dtype) and dtype is None:
            device, dtype = None, device
        if dtype is not None and dtype not in (torch.float32, torch.float64):
            raise MDPTypeError(f"dtype must be torch.float32 or torch.float64; got {dtype}")
        return TabularMDP._from_parts(
            move_tensor(self._matrix, device, dtype),
            self.num_states,
            self.num_actions,
            self.discount,
            self.initial.to(device=device, dtype=dtype),
            None if self._features is None else move_tensor(self._features, device, dtype),
            self._feature_kind,
        )

    def moved_by(self, fn) -> TabularMDP:
        """The MDP moved the way ``fn`` moves a floating tensor, or ``self`` when nothing changes.

        ``fn`` is the function `torch.nn.Module._apply` applies to parameters and buffers
        (from ``.to()``, ``.cuda()``, ``.double()`` …); modules that hold an MDP call this so
        that moving the module moves its MDP too.

        Args:
            fn (Callable[[Tensor], Tensor]): A tensor-to-tensor function.

        Returns:
            A [`TabularMDP`][] on ``fn``'s device and in its floating dtype.

        Raises:
            MDPTypeError: ``fn`` asks for a dtype other than float32 or float64.
        """
        device, dtype = self.move_target(fn)
        if dtype == self.dtype and device == self.device:
            return self
        return self.to(device=device, dtype=dtype)

    def move_target(self, fn) -> tuple[torch.device, torch.dtype]:
        """Where ``fn`` would move this MDP, checked without copying anything.

        Args:
            fn (Callable[[Tensor], Tensor]): A tensor-to-tensor function, as in [`moved_by`][].

        Returns:
            The target device and dtype.

        Raises:
            MDPTypeError: The target dtype is neither float32 nor float64.
        """
        probe = fn(torch.zeros((), dtype=self.dtype, device=self.device))
        if probe.dtype not in (torch.float32, torch.float64):
            raise MDPTypeError(f"dtype must be torch.float32 or torch.float64; got {probe.dtype}")
        return probe.device, probe.dtype

    def require_discounted(self, what: str) -> None:
        """Raise unless γ < 1: ``what`` solves the discounted infinite horizon.

        Args:
            what: The caller, named in the message.

        Raises:
            MDPValidationError: ``discount == 1``.
        """
        if self.discount >= 1.0:
            raise MDPValidationError(
                f"{what} solves the discounted infinite horizon, which needs discount < 1; this MDP has "
                "discount = 1, which serves finite horizons only (soft_value_iteration(..., horizon=H), "
                "MaxEntLikelihood(..., horizon=H), state_occupancy(..., horizon=H))"
            )

    def with_discount(self, discount: float) -> TabularMDP:
        """The same MDP (sharing its tensors) under another discount factor.

        Args:
            discount: The new γ in [0, 1).

        Returns:
            A new [`TabularMDP`][]; derived data (transposes, orderings) is recomputed lazily.
        """
        return TabularMDP._from_parts(
            self._matrix,
            self.num_states,
            self.num_actions,
            check_discount(discount),
            self.initial,
            self._features,
            self._feature_kind,
        )

    # ------------------------------------------------------------------ properties
    @property
    def dtype(self) -> torch.dtype:
        """Floating dtype of every tensor of the MDP."""
        return self._matrix.dtype

    @property
    def device(self) -> torch.device:
        """Device of every tensor of the MDP."""
        return self._matrix.device

    @property
    def is_sparse(self) -> bool:
        """Whether transitions are stored as a CSR matrix."""
        return self._matrix.layout == torch.sparse_csr

    @property
    def transitions(self) -> Tensor:
        """``(S, A, S)`` dense tensor (a view) for dense MDPs; the ``(S·A, S)`` CSR matrix for sparse."""
        if self.is_sparse:
            return self._matrix
        return self._matrix.view(self.num_actions, self.num_states, self.num_states).transpose(0, 1)

    def dense_transitions(self) -> Tensor:
        """``(S, A, S)`` dense transitions, materialized for sparse MDPs (mind the memory)."""
        S, A = self.num_states, self.num_actions
        matrix = self._matrix.to_dense() if self.is_sparse else self._matrix
        return matrix.view(A, S, S).transpose(0, 1)

    @property
    def transition_matrix(self) -> Tensor:
        """The action-major ``(S·A, S)`` matrix ``T`` (docs/math.md, Shapes and conventions), dense or CSR."""
        return self._matrix

    @property
    def transition_matrix_t(self) -> Tensor:
        """``Tᵀ`` of shape ``(S, S·A)``, computed once and kept (used by forward passes)."""
        if self._matrix_t is None:
            self._matrix_t = csr.transpose(self._matrix) if self.is_sparse else self._matrix.t()
        return self._matrix_t

    @property
    def system_rows(self) -> Tensor:
        r"""CSR ``(S·A, S)`` whose row ``a·S + s`` is ``e_sᵀ − γ T[(s, a), :]`` (sparse MDPs).

        ``I − γT^π`` for a deterministic π is exactly the rows ``π(s)·S + s`` of this matrix, so
        policy iteration assembles each system by a row gather, with no sort or merge.
        """
        if self._system_rows is None:
            if not self.is_sparse:
                raise MDPValidationError("system_rows is kept for sparse MDPs only")
            S, A = self.num_states, self.num_actions
            rows = csr.row_indices(self._matrix)
            every_row = torch.arange(A * S, device=self.device)
            self._system_rows = csr.csr_from_coo(
                torch.cat([rows, every_row]),
                torch.cat([self._matrix.col_indices().to(torch.int64), every_row % S]),
                torch.cat([self._matrix.values() * -self.discount, torch.ones_like(every_row, dtype=self.dtype)]),
                (A * S, S),
            )
        return self._system_rows

    @property
    def features(self) -> Tensor | None:
        """Reward features, or ``None`` when the MDP has none.

        Shapes: ``(S, K)``; ``(S, A, K)`` dense; or ``(S·A, K)`` action-major CSR for sparse
        state-action features.
        """
        return self._features

    @property
    def feature_kind(self) -> str | None:
        """``"state"``, ``"state_action"`` or ``None``."""
        return self._feature_kind

    @property
    def num_features(self) -> int:
        """K, the number of reward features (0 when the MDP has none)."""
        return 0 if self._features is None else int(self._features.shape[-1])

    def __repr__(self) -> str:
        layout = "sparse" if self.is_sparse else "dense"
        return (
            f"TabularMDP(num_states={self.num_states}, num_actions={self.num_actions}, "
            f"discount={self.discount}, num_features={self.num_features}, {layout}, "
            f"dtype={self.dtype}, device={self.device})"
        )

    # ------------------------------------------------------------------ products
    def expected_next(self, values: Tensor) -> Tensor:
        r"""``(T V)(s, a) = Σ_{s'} P(s'|s,a) V(s')`` for values ``(..., S)``; returns ``(..., S, A)``."""
        S, A = self.num_states, self.num_actions
        if values.dim() == 1:  # contiguous (S, A): later reductions over actions are much faster
            return (self._matrix @ values).view(A, S).t().contiguous()
        batch = values.shape[:-1]
        flat = self._matrix @ values.reshape(-1, S).t()
        return flat.view(A, S, -1).permute(2, 1, 0).reshape(*batch, S, A)

    def expected_previous(self, weights: Tensor) -> Tensor:
        r"""``(Tᵀ d)(s') = Σ_{s,a} P(s'|s,a) d(s,a)`` for ``d`` of shape ``(..., S, A)``; returns ``(..., S)``."""
        S, A = self.num_states, self.num_actions
        matrix_t = self.transition_matrix_t
        if weights.dim() == 2:
            return matrix_t @ weights.t().reshape(A * S)
        batch = weights.shape[:-2]
        flat = weights.reshape(-1, S, A).permute(2, 1, 0).reshape(A * S, -1)
        return (matrix_t @ flat).t().reshape(*batch, S)

    def policy_matrix(self, policy: Tensor) -> Tensor:
        r"""``T^π`` of shape ``(S, S)``: dense, or CSR for a sparse MDP.

        Args:
            policy: Deterministic ``(S,)`` action indices, or stochastic ``(S, A)`` probabilities.
        """
        S, A = self.num_states, self.num_actions
        if self.is_sparse:
            return csr.csr_from_coo(*self.policy_entries(policy), (S, S))
        if policy.dtype in (torch.int32, torch.int64):
            return self._matrix[policy.to(torch.int64) * S + torch.arange(S, device=self.device)]
        weight = policy.to(self.dtype).t().reshape(A * S)
        return (weight[:, None] * self._matrix).view(A, S, S).sum(0)

    def policy_entries(self, policy: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """COO triplets ``(rows, cols, values)`` of ``T^π``; duplicates are possible and sum.

        Args:
            policy: Deterministic ``(S,)`` action indices, or stochastic ``(S, A)`` probabilities.
        """
        if not self.is_sparse:
            dense = self.policy_matrix(policy)
            nonzero = dense.nonzero(as_tuple=True)
            return nonzero[0], nonzero[1], dense[nonzero]
        S, A = self.num_states, self.num_actions
        if policy.dtype in (torch.int32, torch.int64):
            picked = policy.to(torch.int64) * S + torch.arange(S, device=self.device)
            return csr.gather_rows(self._matrix, picked)
        weight = policy.to(self.dtype).t().reshape(A * S)  # action-major, like the matrix rows
        row_of_entry = csr.row_indices(self._matrix)
        return (
            row_of_entry % S,
            self._matrix.col_indices().to(torch.int64),
            self._matrix.values() * weight[row_of_entry],
        )

    def linear_reward(self, weight: Tensor) -> Tensor:
        r"""``R = Φ w`` for weights ``(..., K)``: ``(..., S)`` for state features, ``(..., S, A)`` otherwise."""
        if self._features is None:
            raise MDPValidationError(
                "linear_reward needs features, but this MDP has none: use a tabular reward, or give the MDP "
                "features (TabularMDP(..., features=...) or to_tabular_mdp(env, features=...))"
            )
        weight = as_tensor(weight)
        if not isinstance(weight, Tensor) or not weight.is_floating_point():
            found = weight.dtype if isinstance(weight, Tensor) else type(weight).__name__
            raise MDPTypeError(f"weight must be a floating torch.Tensor or NumPy array; got {found}")
        K = self.num_features
        if weight.shape[-1:] != (K,):
            raise MDPValidationError(f"weight must have shape (..., {K}) to match features; got {tuple(weight.shape)}")
        S, A = self.num_states, self.num_actions
        batch = weight.shape[:-1]
        columns = weight.reshape(-1, K).t().to(self.dtype)
        if self._features.layout == torch.sparse_csr:  # csr.product: differentiable under torch.func too
            products = csr.product(self._features, columns, self._features_t)
        elif self._feature_kind == "state":
            products = self._features @ columns
        else:
            products = self._features.reshape(S * A, K) @ columns  # rows (s, a), state-major
            return products.t().reshape(*batch, S, A)
        if self._feature_kind == "state":
            return products.t().reshape(*batch, S)
        return products.view(A, S, -1).permute(2, 1, 0).reshape(*batch, S, A)  # CSR rows: (a, s), action-major

    def feature_expectations(self, occupancy: Tensor) -> Tensor:
        r"""``Φᵀ ρ``: features weighted by an occupancy; returns ``(..., K)``.

        The occupancy is ``(..., S, A)`` (or a state measure ``(..., S)`` for state features).
        This is ``V_i^π = ρ^{πT} Φ e_i`` (docs/math.md, Bellman equations and policy evaluation).
        """
        if self._features is None:
            raise MDPValidationError("feature_expectations needs features, but this MDP has none")
        S, A, K = self.num_states, self.num_actions, self.num_features
        occupancy = occupancy.to(self.dtype)
        if self._feature_kind == "state":
            if occupancy.shape[-2:] == (S, A):
                occupancy = occupancy.sum(-1)
            if occupancy.shape[-1:] != (S,):
                raise MDPValidationError(
                    f"occupancy must have shape (..., {S}) or (..., {S}, {A}); got {tuple(occupancy.shape)}"
                )
            batch = occupancy.shape[:-1]
            return (self._features.t() @ occupancy.reshape(-1, S).t()).t().reshape(*batch, K)
        if occupancy.shape[-2:] != (S, A):
            raise MDPValidationError(
                f"occupancy must have shape (..., {S}, {A}) for state-action features; got {tuple(occupancy.shape)}"
            )
        batch = occupancy.shape[:-2]
        if self._features.layout == torch.sparse_csr:  # (A·S, K) action-major
            flat = occupancy.reshape(-1, S, A).transpose(1, 2).reshape(-1, A * S)
            return (self._features.t() @ flat.t()).t().reshape(*batch, K)
        flat = occupancy.reshape(-1, S * A)
        return (flat @ self._features.reshape(S * A, K)).reshape(*batch, K)


def _csr_transpose(features: Tensor | None) -> Tensor | None:
    """CSR features' transpose, made once with the MDP: the backward of every ``Φ w`` uses it."""
    if features is None or features.layout != torch.sparse_csr:
        return None
    return csr.transpose(features)
