"""Rolling a policy out in an exact tabular model: ``s_1 ∼ α``, ``a_h ∼ π(s_h)``, ``s_{h+1} ∼ T``.

Every draw is an inverse-CDF lookup of one float64 uniform from the caller's generator, and the
transition rows are read from a table that is the same for dense and sparse MDPs, so the same
generator state gives the same trajectories whatever the MDP's layout.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, as_tensor, check_int
from torch_mapirl.errors import ArgumentError, DemonstrationError
from torch_mapirl.mdp import TabularMDP, check_initial, check_policy

__all__ = ["sample_trajectories"]


def sample_trajectories(
    mdp: TabularMDP,
    policy: Tensor,
    num_trajectories: int,
    horizon: int,
    generator: torch.Generator | int,
    *,
    initial: Tensor | None = None,
    terminal: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Roll out a policy in the exact model, on the generator's device.

    Args:
        mdp: The MDP (its ``initial`` is α unless ``initial`` is given).
        policy: Deterministic ``(S,)`` actions or stochastic ``(S, A)`` probabilities.
        num_trajectories: M ≥ 1.
        horizon: H ≥ 1 steps per trajectory.
        generator: A ``torch.Generator`` or an int seed; the only source of randomness.
        initial: Optional start distribution overriding ``mdp.initial``.
        terminal: Optional ``(S,)`` bool mask (e.g. ``to_tabular_mdp``'s): a trajectory ends
            with the step that enters a terminal state, as a gymnasium episode does. The draws
            are the same as without the mask; only the lengths change.

    Returns:
        ``(states, actions, lengths)``: ``(M, H)`` int64 tensors (padded past each length) and
        the ``(M,)`` lengths, on the generator's device.

    Raises:
        DemonstrationError: ``num_trajectories`` or ``horizon`` is not an int ≥ 1, or
            ``generator`` is neither a generator nor an int.
        ArgumentError: The policy does not fit the MDP.
        MDPValidationError: ``initial`` is not a distribution over the MDP's states.
        ArgumentError: ``terminal`` is not an ``(S,)`` bool mask.
    """
    num_trajectories = check_int(num_trajectories, "num_trajectories", error=DemonstrationError)
    horizon = check_int(horizon, "horizon", error=DemonstrationError)
    generator = as_generator(generator, error=DemonstrationError)
    device = generator.device
    model = mdp.to(device=device)
    policy, deterministic = check_policy(model, policy)
    start = model.initial if initial is None else check_initial(initial, model.num_states, model.dtype, device)
    values, columns = _padded_rows(model)
    S = model.num_states
    state = _categorical(start.expand(num_trajectories, S), _uniform(num_trajectories, generator))
    ends = None if terminal is None else _terminal_mask(terminal, S, device)
    if ends is not None and bool(ends[state].any()):
        m = int(ends[state].nonzero()[0])
        raise DemonstrationError(
            f"trajectory {m} starts in terminal state {int(state[m])}: give a start distribution (initial=) "
            "without mass on terminal states"
        )
    lengths = torch.full((num_trajectories,), horizon, dtype=torch.int64, device=device)
    states, actions = [], []
    for _ in range(horizon):
        if deterministic:
            action = policy[state]
        else:
            action = _categorical(policy[state], _uniform(num_trajectories, generator))
        states.append(state)
        actions.append(action)
        rows = action * S + state
        state = columns[rows, _categorical(values[rows], _uniform(num_trajectories, generator))]
        if ends is not None:  # the first step that enters a terminal state is the last one
            lengths = torch.where(ends[state] & (lengths == horizon), len(states), lengths)
    return torch.stack(states, 1), torch.stack(actions, 1), lengths


def _terminal_mask(terminal, num_states: int, device) -> Tensor:
    """``terminal`` as an ``(S,)`` bool tensor on ``device``, or raise."""
    terminal = as_tensor(terminal)
    if not isinstance(terminal, Tensor) or terminal.dtype != torch.bool or tuple(terminal.shape) != (num_states,):
        found = f"{terminal.dtype} {tuple(terminal.shape)}" if isinstance(terminal, Tensor) else type(terminal).__name__
        raise ArgumentError(f"terminal must be a ({num_states},) bool mask; got {found}")
    return terminal.to(device)


def _uniform(count: int, generator: torch.Generator) -> Tensor:
    """``count`` float64 uniforms on [0, 1) from ``generator``, on its device."""
    return torch.rand(count, generator=generator, dtype=torch.float64, device=generator.device)


def _padded_rows(mdp: TabularMDP) -> tuple[Tensor, Tensor]:
    """Non-zero transition probabilities of every (s, a) row, left-aligned and zero-padded.

    Dense and sparse MDPs give identical tables (column order, zeros dropped), which is what
    makes their sampled trajectories identical.
    """
    matrix = mdp.transition_matrix
    if matrix.layout == torch.sparse_csr:
        crow = matrix.crow_indices().to(torch.int64)
        counts = crow[1:] - crow[:-1]
        row_of = torch.repeat_interleave(torch.arange(counts.numel(), device=crow.device), counts)
        position = torch.arange(matrix.values().numel(), device=crow.device) - crow[:-1][row_of]
        cols, vals = matrix.col_indices().to(torch.int64), matrix.values()
    else:
        row_of, cols = matrix.nonzero(as_tuple=True)
        vals = matrix[row_of, cols]
        counts = torch.bincount(row_of, minlength=matrix.shape[0])
        position = torch.arange(vals.numel(), device=vals.device) - (torch.cumsum(counts, 0) - counts)[row_of]
    width = max(1, int(counts.max()))
    values = torch.zeros(matrix.shape[0], width, dtype=matrix.dtype, device=matrix.device)
    columns = torch.zeros(matrix.shape[0], width, dtype=torch.int64, device=matrix.device)
    values[row_of, position] = vals
    columns[row_of, position] = cols
    # Pad columns with the row's last real column so that an index at the padding (impossible
    # with u·total < total, but cheap insurance) still lands on a reachable state.
    last = columns.gather(1, (counts.clamp_min(1) - 1)[:, None])
    columns = torch.where(torch.arange(width, device=matrix.device) < counts[:, None], columns, last)
    return values, columns


def _categorical(probabilities: Tensor, uniform: Tensor) -> Tensor:
    """Inverse-CDF draw per row: the first index whose cumulative mass exceeds ``u·total``."""
    cumulative = torch.cumsum(probabilities.to(torch.float64), dim=-1)
    target = (uniform * cumulative[..., -1])[..., None]
    return torch.searchsorted(cumulative, target, right=True).squeeze(-1)
