r"""Exact MDP solvers: value iteration, policy iteration, policy evaluation, soft value iteration.

All accept a reward ``(..., S)`` (state-only, ``R(s, a) = r(s)``) or ``(..., S, A)`` with any
leading batch dims, dense or sparse MDPs, float32/float64 and any device (SPEC §1).

Policy iteration is the recommended solver at γ = 0.99: each step evaluates the policy exactly
with one factorization of ``I − γT^π`` (:mod:`torch_mapirl.mdp.linalg`), and ties are broken
deterministically — keep the current action when it is within a tolerance of the best,
otherwise take the lowest index among the near-best actions — so it cannot cycle and two
solvers that agree to rounding return the same policy (SPEC §1, §9.1).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError, ConvergenceWarning
from torch_mapirl.mdp._checks import check_policy, check_reward, tie_tolerance
from torch_mapirl.mdp.linalg import Factorization
from torch_mapirl.mdp.systems import _factorize_policy, factorize_policy, policy_system
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = [
    "SolveResult",
    "SoftSolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "greedy_policy",
    "q_from_values",
    "policy_system",
    "factorize_policy",
]

# Default convergence tolerance of value sweeps relative to max(1, ‖V‖∞): SPEC §1 uses 1e-12
# in float64; float32 rounding alone is ~1e-7 relative, so it gets 1e-6.
_SWEEP_RTOL = {torch.float64: 1e-12, torch.float32: 1e-6}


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
        """The single factorization of an unbatched policy-iteration result."""
        if len(self.factorizations) != 1:
            raise ArgumentError(
                f"this result holds {len(self.factorizations)} factorizations; "
                "use .factorizations for a batch (value iteration keeps none)"
            )
        return self.factorizations[0]


@dataclass(frozen=True)
class SoftSolveResult:
    r"""Soft (maximum-entropy) values, SPEC §3.5.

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


# ---------------------------------------------------------------------- building blocks
def q_from_values(mdp: TabularMDP, reward: Tensor, values: Tensor) -> Tensor:
    r"""``Q(s, a) = R(s, a) + γ Σ_{s'} P(s'|s,a) V(s')`` (SPEC §1, Eq. 1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        values: ``(..., S)``, broadcastable against the reward's batch dims.

    Returns:
        ``(..., S, A)`` action values.
    """
    reward, state_only = check_reward(mdp, reward)
    if values.shape[-1:] != (mdp.num_states,):
        raise ArgumentError(
            f"values must have shape (..., {mdp.num_states}); got {tuple(values.shape)}"
        )
    return _q(mdp, reward, state_only, values.to(device=mdp.device, dtype=mdp.dtype))


def _q(mdp: TabularMDP, reward: Tensor, state_only: bool, values: Tensor) -> Tensor:
    future = mdp.expected_next(values).mul_(mdp.discount)
    return future.add_(reward[..., None] if state_only else reward)


def near_best(q: Tensor, rtol: float | None = None) -> Tensor:
    """``(..., S, A)`` mask of the actions within ``rtol·max(1, max|q|)`` of each state's best."""
    rtol = tie_tolerance(q.dtype) if rtol is None else rtol
    scale = q.detach().abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1.0)
    return q >= q.amax(-1, keepdim=True) - rtol * scale


def greedy_policy(q: Tensor, *, current: Tensor | None = None, rtol: float | None = None) -> Tensor:
    """The greedy policy of ``q`` with the deterministic tie-breaking of SPEC §1.

    An action is *near-best* when ``q(s, a) ≥ max_b q(s, b) − rtol·max(1, max|q|)``. The current
    action is kept when it is near-best; otherwise the lowest-index near-best action is taken.

    Args:
        q: ``(..., S, A)`` action values.
        current: Optional ``(..., S)`` current policy to keep on ties.
        rtol: Relative tie tolerance; defaults to 1e-9 (float64) or 1e-4 (float32).

    Returns:
        ``(..., S)`` int64 actions.
    """
    if q.dim() < 2:
        raise ArgumentError(f"q must have shape (..., S, A); got {tuple(q.shape)}")
    near = near_best(q, rtol)
    policy = near.to(torch.uint8).argmax(-1)
    if current is not None:
        keep = near.gather(-1, current[..., None].to(torch.int64)).squeeze(-1)
        policy = torch.where(keep, current.to(torch.int64), policy)
    return policy


def _policy_reward(reward: Tensor, state_only: bool, policy: Tensor, deterministic: bool) -> Tensor:
    """``R^π``: the reward of following ``policy`` for one step, ``(..., S)``."""
    if state_only:
        return reward
    if deterministic:
        return reward.gather(-1, policy[..., None]).squeeze(-1)
    return (reward * policy).sum(-1)


# ---------------------------------------------------------------------- policy evaluation
def policy_evaluation(mdp: TabularMDP, reward: Tensor, policy: Tensor, *, backend: str = "auto") -> Tensor:
    r"""Exact values ``V^π = (I − γT^π)^{-1} R^π`` by one linear solve per policy (Eq. 1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        policy: Deterministic ``(..., S)`` int actions, or stochastic ``(..., S, A)``
            probabilities; batch dims broadcast against the reward's.
        backend: Linear-solve backend (:func:`~torch_mapirl.mdp.linalg.factorize`).

    Returns:
        ``(..., S)`` values.
    """
    reward, state_only = check_reward(mdp, reward)
    policy, deterministic = check_policy(mdp, policy)
    reward_batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    policy_batch = policy.shape[:-1] if deterministic else policy.shape[:-2]
    batch = torch.broadcast_shapes(reward_batch, policy_batch)
    tail_r = reward.shape[len(reward_batch):]
    tail_p = policy.shape[len(policy_batch):]
    rewards = reward.expand(*batch, *tail_r).reshape(-1, *tail_r)
    policies = policy.expand(*batch, *tail_p).reshape(-1, *tail_p)
    values = [
        _factorize_policy(mdp, p, backend).solve(_policy_reward(r, state_only, p, deterministic))
        for r, p in zip(rewards, policies, strict=False)
    ]
    return torch.stack(values).reshape(*batch, mdp.num_states)


# ---------------------------------------------------------------------- policy iteration
def policy_iteration(
    mdp: TabularMDP,
    reward: Tensor,
    *,
    initial_policy: Tensor | None = None,
    max_iterations: int = 1000,
    backend: str = "auto",
) -> SolveResult:
    r"""Howard's policy iteration with exact evaluation and warm starts (SPEC §1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        initial_policy: ``(..., S)`` warm start (e.g. the policy of a nearby reward); action 0
            everywhere when omitted, as in the authors' code.
        max_iterations: Cap on improvement steps per batch element.
        backend: Linear-solve backend (:func:`~torch_mapirl.mdp.linalg.factorize`).

    Returns:
        A :class:`SolveResult` with the factorization of the final policy's system.
    """
    reward, state_only = check_reward(mdp, reward)
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    S = mdp.num_states
    flat = reward.reshape(-1, *reward.shape[len(batch):])
    if initial_policy is None:
        starts = torch.zeros(flat.shape[0], S, dtype=torch.int64, device=mdp.device)
    else:
        initial_policy, deterministic = check_policy(mdp, initial_policy, "initial_policy")
        if not deterministic:
            raise ArgumentError("initial_policy must be deterministic (integer actions)")
        starts = initial_policy.expand(*batch, S).reshape(-1, S)
    outputs = [
        _policy_iteration_single(mdp, r, state_only, p, backend, max_iterations)
        for r, p in zip(flat, starts, strict=False)
    ]
    return SolveResult(
        q=torch.stack([o[0] for o in outputs]).reshape(*batch, S, mdp.num_actions),
        values=torch.stack([o[1] for o in outputs]).reshape(*batch, S),
        policy=torch.stack([o[2] for o in outputs]).reshape(*batch, S),
        iterations=max(o[4] for o in outputs),
        converged=all(o[5] for o in outputs),
        factorizations=tuple(o[3] for o in outputs),
    )


def _policy_iteration_single(mdp, reward, state_only, policy, backend, max_iterations):
    for iteration in range(1, max_iterations + 1):
        factorization = _factorize_policy(mdp, policy, backend)
        values = factorization.solve(_policy_reward(reward, state_only, policy, True))
        q = _q(mdp, reward, state_only, values)
        improved = greedy_policy(q, current=policy)
        if torch.equal(improved, policy):
            return q, values, policy, factorization, iteration, True
        policy = improved
    warnings.warn(
        f"policy_iteration stopped at max_iterations={max_iterations} with the policy still changing",
        ConvergenceWarning,
        stacklevel=3,
    )
    return q, values, policy, factorization, max_iterations, False


# ---------------------------------------------------------------------- value iteration
def value_iteration(
    mdp: TabularMDP,
    reward: Tensor,
    *,
    rtol: float | None = None,
    max_iterations: int = 10_000,
    initial_values: Tensor | None = None,
) -> SolveResult:
    r"""Value iteration ``V ← max_a (R_a + γ T_a V)``, batched over rewards (SPEC §1).

    Starts from ``V₀ = max_a R`` (or ``initial_values``) and stops when the sup-norm change of
    a sweep falls below ``rtol·max(1, ‖V‖∞)`` for every batch element.

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        rtol: Relative stopping tolerance; 1e-12 (float64) or 1e-6 (float32) by default.
        max_iterations: Sweep cap (warns with :class:`ConvergenceWarning` when reached).
        initial_values: Optional ``(..., S)`` starting values.

    Returns:
        A :class:`SolveResult` (no factorizations).
    """
    reward, state_only = check_reward(mdp, reward)
    S, A, gamma = mdp.num_states, mdp.num_actions, mdp.discount
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    rtol = _SWEEP_RTOL[mdp.dtype] if rtol is None else rtol
    # Column layout (S·A, b), action-major, so one sparse mat-mat product does a whole sweep.
    reward_cols = reward_columns(mdp, reward, state_only)
    if initial_values is None:
        values = reward_cols.view(A, S, -1).amax(0).contiguous()
    else:
        values = initial_values.to(mdp.device, mdp.dtype).expand(*batch, S).reshape(-1, S).t().contiguous()
    matrix = mdp.transition_matrix
    values, iteration, converged = _sweep(matrix, reward_cols, values, gamma, A, rtol, max_iterations)
    if not converged:
        warnings.warn(
            f"value_iteration reached max_iterations={max_iterations} before rtol={rtol:g}",
            ConvergenceWarning,
            stacklevel=2,
        )
    values = values.t().reshape(*batch, S)
    q = _q(mdp, reward, state_only, values)
    return SolveResult(q, values, greedy_policy(q), iteration, converged)


# The convergence test costs as much as a sweep at small sizes, so it runs every few sweeps;
# at most _CHECK_EVERY − 1 extra sweeps are done, each only tightening the result.
_CHECK_EVERY = 8


def _sweep(matrix, reward_cols, values, gamma, num_actions, rtol, max_iterations):
    """Bellman sweeps on column-stacked values ``(S, b)``; returns (values, sweeps, converged)."""
    S = values.shape[0]
    single = values.shape[1] == 1
    reward_vec = reward_cols[:, 0].contiguous()
    current = values[:, 0].contiguous() if single else values
    for iteration in range(1, max_iterations + 1):
        if single:
            updated = torch.addmv(reward_vec, matrix, current, alpha=gamma).view(num_actions, S).amax(0)
        else:
            updated = torch.addmm(reward_cols, matrix, current, alpha=gamma).view(num_actions, S, -1).amax(0)
        if iteration % _CHECK_EVERY == 0 or iteration == max_iterations:
            change = (updated - current).abs().amax(0)
            scale = updated.abs().amax(0).clamp_min(1.0)
            if bool((change <= rtol * scale).all()):
                return (updated[:, None] if single else updated), iteration, True
        current = updated
    return (current[:, None] if single else current), max_iterations, False


# ---------------------------------------------------------------------- soft value iteration
def soft_value_iteration(
    mdp: TabularMDP,
    reward: Tensor,
    *,
    horizon: int | None = None,
    temperature: float = 1.0,
    discount: float | None = None,
    method: str = "newton",
    rtol: float | None = None,
    max_iterations: int | None = None,
    backend: str = "auto",
) -> SoftSolveResult:
    r"""Soft Bellman backups ``Q = R + γTV``, ``V = τ·logsumexp_a(Q/τ)`` (SPEC §3.5).

    Finite horizon ``H``: ``H`` backward steps from ``V_H = 0``, returning every ``Q_t``.
    Infinite horizon: the soft Bellman fixed point, either by plain sweeps
    (``method="iteration"``) or by Newton's method (``method="newton"``, the default), which
    here is exactly soft policy iteration — evaluate the softmax policy with one linear solve
    including its entropy, then improve — and converges in a handful of steps at γ = 0.99
    where sweeps need thousands.

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        horizon: Number of decision steps, or ``None`` for the discounted infinite horizon.
        temperature: τ > 0.
        discount: Override of γ; for a finite horizon γ = 1 is allowed (Ziebart's variant).
        method: ``"newton"`` or ``"iteration"`` (infinite horizon only).
        rtol: Relative stopping tolerance of the infinite-horizon residual ``‖B(V) − V‖∞``.
        max_iterations: Cap (default 100 Newton steps or 100 000 sweeps).
        backend: Linear-solve backend for Newton steps.

    Returns:
        A :class:`SoftSolveResult`.
    """
    reward, state_only = check_reward(mdp, reward)
    if not temperature > 0:
        raise ArgumentError(f"temperature must be > 0; got {temperature}")
    gamma = mdp.discount if discount is None else float(discount)
    if horizon is not None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ArgumentError(f"horizon must be a positive int or None; got {horizon!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ArgumentError(f"discount must lie in [0, 1] for a finite horizon; got {gamma}")
        return _soft_finite(mdp, reward, state_only, horizon, temperature, gamma)
    if not 0.0 <= gamma < 1.0:
        raise ArgumentError(f"discount must lie in [0, 1) for the infinite horizon; got {gamma}")
    if method not in ("newton", "iteration"):
        raise ArgumentError(f"method must be 'newton' or 'iteration'; got {method!r}")
    rtol = _SWEEP_RTOL[mdp.dtype] if rtol is None else rtol
    if method == "iteration":
        return _soft_sweeps(mdp, reward, state_only, temperature, gamma, rtol, max_iterations or 100_000)
    return _soft_newton(mdp, reward, state_only, temperature, gamma, rtol, max_iterations or 100, backend)


def _soft_backup(mdp, reward, state_only, values, temperature, gamma):
    q = mdp.expected_next(values).mul_(gamma).add_(reward[..., None] if state_only else reward)
    return q, temperature * torch.logsumexp(q / temperature, dim=-1)


def reward_columns(mdp: TabularMDP, reward: Tensor, state_only: bool) -> Tensor:
    """A reward batch ``(..., S[, A])`` as action-major columns ``(S·A, b)`` (row ``a·S + s``)."""
    S, A = mdp.num_states, mdp.num_actions
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    sa = (reward[..., None].expand(*batch, S, A) if state_only else reward).reshape(-1, S, A)
    return sa.permute(2, 1, 0).reshape(A * S, -1).contiguous()


def soft_backups(mdp: TabularMDP, reward_cols: Tensor, horizon: int, temperature: float = 1.0,
                 gamma: float | None = None) -> tuple[Tensor, Tensor]:
    """``horizon`` soft backups from ``V_H = 0`` in the action-major layout.

    One mat-vec (or mat-mat for several rewards) and one log-sum-exp over the leading action
    axis per step; contiguous reductions over a leading axis of size A are ~1.5× faster than
    over a trailing one.

    Args:
        mdp: The MDP.
        reward_cols: ``(S·A, b)`` from :func:`reward_columns`.
        horizon: H ≥ 1.
        temperature: τ.
        gamma: Discount (the MDP's by default).

    Returns:
        ``q`` of shape ``(H, A, S, b)`` and ``values`` of shape ``(H, S, b)``, time-ordered ``t = 0..H−1``.
    """
    S, A = mdp.num_states, mdp.num_actions
    gamma = mdp.discount if gamma is None else gamma
    single = reward_cols.shape[1] == 1
    matrix = mdp.transition_matrix
    if single and temperature == 1.0:
        # one reward: write every step into preallocated rows (no per-step lists or stacking)
        q = torch.empty(horizon, A * S, dtype=mdp.dtype, device=mdp.device)
        values = torch.zeros(horizon + 1, S, dtype=mdp.dtype, device=mdp.device)
        reward = reward_cols[:, 0]
        for t in range(horizon - 1, -1, -1):
            torch.addmv(reward, matrix, values[t + 1], alpha=gamma, out=q[t])
            torch.logsumexp(q[t].view(A, S), 0, out=values[t])
        return q.view(horizon, A, S, 1), values[:horizon, :, None]
    values = torch.zeros(S, reward_cols.shape[1], dtype=mdp.dtype, device=mdp.device)
    qs, vs = [], []
    for _ in range(horizon):
        if single:
            q = torch.addmv(reward_cols[:, 0], matrix, values[:, 0], alpha=gamma).view(A, S, 1)
        else:
            q = torch.addmm(reward_cols, matrix, values, alpha=gamma).view(A, S, -1)
        values = torch.logsumexp(q, 0) if temperature == 1.0 else temperature * torch.logsumexp(q / temperature, 0)
        qs.append(q)
        vs.append(values)
    return torch.stack(qs[::-1]), torch.stack(vs[::-1])


def _soft_finite(mdp, reward, state_only, horizon, temperature, gamma) -> SoftSolveResult:
    S, A = mdp.num_states, mdp.num_actions
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    q, v = soft_backups(mdp, reward_columns(mdp, reward, state_only), horizon, temperature, gamma)
    q = q.permute(3, 0, 2, 1).reshape(*batch, horizon, S, A)
    v = v.permute(2, 0, 1).reshape(*batch, horizon, S)
    return SoftSolveResult(q, v, (q - v[..., None]) / temperature, horizon, True)


def _soft_sweeps(mdp, reward, state_only, temperature, gamma, rtol, max_iterations):
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    values = torch.zeros(*batch, mdp.num_states, dtype=mdp.dtype, device=mdp.device)
    converged, iteration = False, max_iterations
    for sweep in range(1, max_iterations + 1):
        _, updated = _soft_backup(mdp, reward, state_only, values, temperature, gamma)
        change = (updated - values).abs().amax(-1)
        values = updated
        if bool((change <= rtol * values.abs().amax(-1).clamp_min(1.0)).all()):
            converged, iteration = True, sweep
            break
    if not converged:
        warnings.warn(
            f"soft value iteration reached max_iterations={max_iterations} before rtol={rtol:g}",
            ConvergenceWarning,
            stacklevel=3,
        )
    q, values = _soft_backup(mdp, reward, state_only, values, temperature, gamma)
    return SoftSolveResult(q, values, (q - values[..., None]) / temperature, iteration, converged)


def _soft_newton(mdp, reward, state_only, temperature, gamma, rtol, max_iterations, backend):
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    flat = reward.reshape(-1, *reward.shape[len(batch):])
    results = [
        _soft_newton_single(mdp, r, state_only, temperature, gamma, rtol, max_iterations, backend)
        for r in flat
    ]
    S, A = mdp.num_states, mdp.num_actions
    q = torch.stack([r[0] for r in results]).reshape(*batch, S, A)
    values = torch.stack([r[1] for r in results]).reshape(*batch, S)
    return SoftSolveResult(
        q,
        values,
        (q - values[..., None]) / temperature,
        max(r[2] for r in results),
        all(r[3] for r in results),
    )


def _soft_newton_single(mdp, reward, state_only, temperature, gamma, rtol, max_iterations, backend):
    r"""Newton on ``V = B(V)``: ``V ← (I − γT^π)^{-1}(B(V) − γT^π V)`` with ``π = softmax(Q/τ)``."""
    sa_reward = reward[:, None] if state_only else reward
    values = torch.zeros(mdp.num_states, dtype=mdp.dtype, device=mdp.device)
    system_mdp = mdp if gamma == mdp.discount else _with_discount(mdp, gamma)
    for iteration in range(1, max_iterations + 1):
        q, backed_up = _soft_backup(mdp, reward, state_only, values, temperature, gamma)
        if float((backed_up - values).abs().max()) <= rtol * max(1.0, float(backed_up.abs().max())):
            return q, backed_up, iteration, True
        policy = torch.softmax(q / temperature, dim=-1)
        # B(V) − γT^πV = Σ_a π(a|s)(R(s,a) − τ log π(a|s)): reward plus entropy bonus of π.
        rhs = backed_up - (policy * (q - sa_reward)).sum(-1)
        values = _factorize_policy(system_mdp, policy, backend).solve(rhs)
    warnings.warn(
        f"soft Newton iteration reached max_iterations={max_iterations} before rtol={rtol:g}",
        ConvergenceWarning,
        stacklevel=4,
    )
    q, backed_up = _soft_backup(mdp, reward, state_only, values, temperature, gamma)
    return q, backed_up, max_iterations, False


def _with_discount(mdp: TabularMDP, gamma: float) -> TabularMDP:
    return TabularMDP._from_parts(
        mdp.transition_matrix, mdp.num_states, mdp.num_actions, gamma, mdp.initial,
        mdp.features, mdp.feature_kind,
    )
