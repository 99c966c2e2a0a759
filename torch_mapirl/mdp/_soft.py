r"""Soft (maximum-entropy) Bellman backups ``Q = R + γTV``, ``V = τ·logsumexp_a(Q/τ)``.

The finite horizon runs ``H`` backward steps from ``V_H = 0``; the infinite horizon finds the
soft fixed point by plain sweeps or by Newton's method, which here is exactly soft policy
iteration (evaluate the softmax policy, entropy included, with one linear solve; improve).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int, check_tolerance
from torch_mapirl.errors import ArgumentError, ConvergenceWarning
from torch_mapirl.mdp._checks import CheckedReward, center_reward, check_reward, reward_columns
from torch_mapirl.mdp._policies import factorize_policy
from torch_mapirl.mdp._solvers import SWEEP_RTOL, SoftSolveResult
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = ["soft_value_iteration", "soft_backups", "soft_newton_fixed_point"]

_METHODS = ("newton", "iteration")


@dataclass(frozen=True)
class _SoftProblem:
    """One infinite-horizon soft Bellman problem: the MDP, the reward and the backup's constants."""

    mdp: TabularMDP
    reward: CheckedReward
    temperature: float
    gamma: float
    rtol: float

    def backup(self, values: Tensor) -> tuple[Tensor, Tensor]:
        """``(Q, V)`` of one soft backup of ``values``."""
        reward = self.reward.tensor
        return _backup(
            self.mdp, reward[..., None] if self.reward.state_only else reward, values, self.gamma, self.temperature
        )

    @functools.cached_property
    def reward_scale(self) -> Tensor:
        """``(*batch)`` ``‖R‖∞``, computed once: the floor of the residual test in every iteration."""
        tail = tuple(range(len(self.reward.batch), self.reward.tensor.dim()))
        return self.reward.tensor.abs().amax(dim=tail)

    def scale(self, values: Tensor) -> Tensor:
        """``(*batch)`` ``max(‖V‖∞, ‖R‖∞)``: what the residual is measured against."""
        return torch.maximum(values.abs().amax(-1), self.reward_scale)

    def result(self, q: Tensor, values: Tensor, iterations: int, converged: bool) -> SoftSolveResult:
        """Package ``(Q, V)`` with the soft-optimal log-policy."""
        return SoftSolveResult(q, values, (q - values[..., None]) / self.temperature, iterations, converged)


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
    r"""Soft Bellman backups ``Q = R + γTV``, ``V = τ·logsumexp_a(Q/τ)``.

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
        A [`SoftSolveResult`][].

    Raises:
        ArgumentError: A non-positive temperature or horizon, a discount outside its range, or
            an unknown method.
    """
    checked = check_reward(mdp, reward)
    if not temperature > 0:
        raise ArgumentError(f"temperature must be > 0; got {temperature}")
    gamma = mdp.discount if discount is None else float(discount)
    check_int(horizon, "horizon", allow_none=True)
    if horizon is not None:
        if not 0.0 <= gamma <= 1.0:
            raise ArgumentError(f"discount must lie in [0, 1] for a finite horizon; got {gamma}")
        return _soft_finite(mdp, checked, horizon, temperature, gamma)
    if not 0.0 <= gamma < 1.0:
        raise ArgumentError(
            f"discount must lie in [0, 1) for the infinite horizon; got {gamma} (pass horizon=H for γ = 1)"
        )
    if method not in _METHODS:
        raise ArgumentError(f"method must be 'newton' or 'iteration'; got {method!r}")
    rtol = SWEEP_RTOL[mdp.dtype] if rtol is None else check_tolerance(rtol, "rtol")
    check_int(max_iterations, "max_iterations", allow_none=True)
    # solved without the reward's mid-range, which only shifts every value (mdp.centering)
    centered = center_reward(checked, gamma)
    problem = _SoftProblem(mdp, centered.reward, temperature, gamma, rtol)
    if method == "iteration":
        result = _soft_sweeps(problem, max_iterations or 100_000)
    else:
        result = _soft_newton(problem, max_iterations or 100, backend)
    result = dataclasses.replace(
        result, q=centered.restore_values(result.q), values=centered.restore_values(result.values)
    )
    if not result.converged:
        warnings.warn(
            f"soft value iteration ({method}) reached max_iterations={result.iterations} before rtol={problem.rtol:g}",
            ConvergenceWarning,
            stacklevel=2,
        )
    return result


def soft_backups(
    mdp: TabularMDP, reward_cols: Tensor, horizon: int, temperature: float = 1.0, gamma: float | None = None
) -> tuple[Tensor, Tensor]:
    """``horizon`` soft backups from ``V_H = 0`` in the action-major layout.

    One mat-vec (or mat-mat for several rewards) and one log-sum-exp over the leading action
    axis per step; contiguous reductions over a leading axis of size A are ~1.5× faster than
    over a trailing one.

    Args:
        mdp: The MDP.
        reward_cols: ``(S·A, b)`` from `reward_columns`.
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


def _soft_finite(mdp: TabularMDP, reward: CheckedReward, horizon: int, temperature: float, gamma: float):
    S, A = mdp.num_states, mdp.num_actions
    q, v = soft_backups(mdp, reward_columns(mdp, reward), horizon, temperature, gamma)
    q = q.permute(3, 0, 2, 1).reshape(*reward.batch, horizon, S, A)
    v = v.permute(2, 0, 1).reshape(*reward.batch, horizon, S)
    return SoftSolveResult(q, v, (q - v[..., None]) / temperature, horizon, True)


def _soft_sweeps(problem: _SoftProblem, max_iterations: int) -> SoftSolveResult:
    mdp = problem.mdp
    values = torch.zeros(*problem.reward.batch, mdp.num_states, dtype=mdp.dtype, device=mdp.device)
    converged, iteration = False, max_iterations
    for sweep in range(1, max_iterations + 1):
        _, updated = problem.backup(values)
        change = (updated - values).abs().amax(-1)
        values = updated
        if bool((change <= problem.rtol * problem.scale(values)).all()):
            converged, iteration = True, sweep
            break
    q, values = problem.backup(values)
    return problem.result(q, values, iteration, converged)


def _soft_newton(problem: _SoftProblem, max_iterations: int, backend: str) -> SoftSolveResult:
    mdp, reward = problem.mdp, problem.reward
    singles = [
        _SoftProblem(mdp, single, problem.temperature, problem.gamma, problem.rtol) for single in reward.unbatched()
    ]
    results = [_newton_single(single, max_iterations, backend) for single in singles]
    S, A = mdp.num_states, mdp.num_actions
    q = torch.stack([r.q for r in results]).reshape(*reward.batch, S, A)
    values = torch.stack([r.values for r in results]).reshape(*reward.batch, S)
    return problem.result(q, values, max(r.iterations for r in results), all(r.converged for r in results))


def _newton_single(problem: _SoftProblem, max_iterations: int, backend: str) -> SoftSolveResult:
    r"""Newton on ``V = B(V)`` from ``V = 0`` ([`soft_newton_fixed_point`][])."""
    q, values, iterations, converged = soft_newton_fixed_point(
        problem.mdp,
        problem.reward.state_action(problem.mdp.num_actions),
        temperature=problem.temperature,
        gamma=problem.gamma,
        rtol=problem.rtol,
        max_iterations=max_iterations,
        backend=backend,
    )
    return problem.result(q, values, iterations, converged)


def soft_newton_fixed_point(
    mdp: TabularMDP,
    sa_reward: Tensor,
    *,
    temperature: float,
    gamma: float,
    rtol: float,
    max_iterations: int,
    backend: str = "auto",
    start: Tensor | None = None,
) -> tuple[Tensor, Tensor, int, bool]:
    r"""The infinite-horizon soft fixed point of one reward by Newton's method (soft policy iteration).

    Each step evaluates the softmax policy of the current values, entropy included, with one
    linear solve: ``V ← (I − γT^π)^{-1} Σ_a π(a|s)(R(s,a) − τ log π(a|s))``. It converges
    quadratically near the fixed point and monotonically from any start, so a handful of steps
    suffice at γ = 0.9999, where plain sweeps contract by only 1e-4 each. Callers that solve a
    sequence of nearby rewards (a fit) pass the last fixed point as ``start``.

    Args:
        mdp: The MDP.
        sa_reward: ``(S, A)`` reward, already checked and on the MDP's dtype and device.
        temperature: τ > 0.
        gamma: The discount, in [0, 1).
        rtol: Stop when ``‖B(V) − V‖∞ ≤ rtol · max(‖B(V)‖∞, ‖R‖∞)``.
        max_iterations: Cap on Newton steps.
        backend: Linear-solve backend ([`factorize`][torch_mapirl.mdp.factorize]).
        start: ``(S,)`` starting values; zeros when omitted.

    Returns:
        ``(Q, V, iterations, converged)`` with ``Q`` of shape ``(S, A)`` and ``V = B(V)`` the last backup.
    """
    values = torch.zeros(mdp.num_states, dtype=mdp.dtype, device=mdp.device) if start is None else start
    system_mdp = mdp if gamma == mdp.discount else mdp.with_discount(gamma)
    floor = float(sa_reward.abs().max())
    q = backed_up = None
    for iteration in range(1, max_iterations + 1):
        q, backed_up = _backup(mdp, sa_reward, values, gamma, temperature)
        if float((backed_up - values).abs().max()) <= rtol * max(float(backed_up.abs().max()), floor):
            return q, backed_up, iteration, True
        policy = torch.softmax(q / temperature, dim=-1)
        # B(V) − γT^πV = Σ_a π(a|s)(R(s,a) − τ log π(a|s)): reward plus entropy bonus of π.
        rhs = backed_up - (policy * (q - sa_reward)).sum(-1)
        values = factorize_policy(system_mdp, policy, backend, validate=False).solve(rhs)
    return (*_backup(mdp, sa_reward, values, gamma, temperature), max_iterations, False)


def _backup(mdp: TabularMDP, reward: Tensor, values: Tensor, gamma: float, temperature: float) -> tuple[Tensor, Tensor]:
    """One soft backup: ``Q = R + γTV`` (``reward`` broadcasts over actions) and ``V = τ·logsumexp(Q/τ)``."""
    q = mdp.expected_next(values).mul_(gamma).add_(reward)
    return q, temperature * torch.logsumexp(q / temperature, dim=-1)
