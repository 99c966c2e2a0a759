r"""Transition probabilities estimated from observed moves: the first stage of a two-stage estimate.

Two forms, both maximum likelihood given the moves ``(s_t, a_t) → s_{t+1}`` inside each trajectory:

* ``"counts"``: one multinomial per (state, action), ``P̂(s'|s, a) = (n(s, a, s') + λ) / (n(s, a) + λS)``
  with additive smoothing λ ≥ 0 (λ = 0 is the MLE). A pair never left has no estimate: it is
  refused unless λ > 0, or ``unobserved="stay"`` makes it absorbing.
* ``"increments"``: Rust's (1987) structured form for an ordered state such as mileage bins:
  the state moves up by ``j = s_{t+1} − base`` with one probability vector ``p_j`` shared by all
  states, where ``base = s_t``, or the state an action resets to (``resets={replace: 0}``).
  Moves past the last state stay in it (the top bin absorbs), as in Rust's model.

The estimate carries its counts and log-likelihood (``Σ n log p̂``), so that the full
likelihood of Rust's Table IX is the choice log-likelihood plus this one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl.errors import ArgumentError, DemonstrationError
from torch_mapirl.mdp import TabularMDP

__all__ = ["TransitionEstimate", "estimate_transitions", "increment_transitions"]

_FORMS = ("counts", "increments")
_UNOBSERVED = ("error", "stay")


@dataclass(frozen=True)
class TransitionEstimate:
    """Estimated transitions with the counts behind them.

    Attributes:
        transitions: ``(S, A, S)`` float64 probabilities; rows sum to 1.
        counts: ``(S, A, S)`` observed moves (``"counts"``) or ``(J + 1,)`` increment counts.
        increment_probabilities: ``(J + 1,)`` ``p̂_j`` for the increment form, else ``None``.
        num_moves: The number of observed moves used.
        log_likelihood: ``Σ n log p̂`` of the moves under the estimate.
        form: ``"counts"`` or ``"increments"``.
    """

    transitions: Tensor
    counts: Tensor
    increment_probabilities: Tensor | None
    num_moves: int
    log_likelihood: float
    form: str

    def increment_standard_errors(self) -> Tensor:
        """Multinomial standard errors ``√(p̂_j(1 − p̂_j)/n)`` of the increment probabilities."""
        if self.increment_probabilities is None:
            raise ArgumentError("increment_standard_errors needs form='increments'")
        p = self.increment_probabilities
        return torch.sqrt(p * (1 - p) / self.num_moves)

    def mdp(self, discount: float, *, features=None, initial=None) -> TabularMDP:
        """A [`TabularMDP`][] with these transitions.

        Args:
            discount: γ (the agent's discount).
            features (Tensor | None): Optional features (see [`TabularMDP`][]).
            initial (Tensor | None): Optional start distribution.

        Returns:
            The MDP, in float64.
        """
        return TabularMDP(self.transitions, discount, initial=initial, features=features)


def estimate_transitions(
    demonstrations,
    num_states: int,
    num_actions: int,
    *,
    form: str = "counts",
    smoothing: float = 0.0,
    unobserved: str = "error",
    resets: Mapping[int, int] | None = None,
    max_increment: int | None = None,
) -> TransitionEstimate:
    """Estimate ``P(s'|s, a)`` from the moves inside the demonstrations' trajectories.

    Args:
        demonstrations (Demonstrations): Trajectories (one-step ones hold no moves).
        num_states: S.
        num_actions: A.
        form: ``"counts"`` (a multinomial per pair) or ``"increments"`` (Rust's shared increments).
        smoothing: λ ≥ 0 added to every count (``"counts"`` only).
        unobserved: For ``"counts"`` with λ = 0, what a pair never left becomes: ``"error"``
            (refuse, naming it) or ``"stay"`` (absorbing).
        resets: For ``"increments"``: actions that move the state to a fixed base first,
            e.g. ``{1: 0}`` for Rust's replacement.
        max_increment: For ``"increments"``: the largest ``j`` (default: the largest observed).

    Returns:
        A [`TransitionEstimate`][].

    Raises:
        ArgumentError: An unknown form or option, a negative smoothing, or options of the other form.
        DemonstrationError: No moves, an index outside the sizes, a move down without a reset
            (increments), or a pair never left (counts, λ = 0, ``unobserved="error"``).
    """
    if form not in _FORMS:
        raise ArgumentError(f"form must be one of {_FORMS}; got {form!r}")
    if unobserved not in _UNOBSERVED:
        raise ArgumentError(f"unobserved must be one of {_UNOBSERVED}; got {unobserved!r}")
    if not (isinstance(smoothing, (int, float)) and math.isfinite(smoothing) and smoothing >= 0):
        raise ArgumentError(f"smoothing must be a finite number >= 0; got {smoothing!r}")
    demonstrations.check_mdp(_Sizes(num_states, num_actions))
    states, actions, following = _moves(demonstrations)
    if form == "counts":
        if resets is not None or max_increment is not None:
            raise ArgumentError("resets and max_increment belong to form='increments'")
        return _counts_estimate(states, actions, following, num_states, num_actions, float(smoothing), unobserved)
    if smoothing:
        raise ArgumentError("smoothing belongs to form='counts'")
    return _increments_estimate(
        states,
        actions,
        following,
        num_states,
        num_actions,
        _checked_resets(resets, num_states, num_actions),
        max_increment,
    )


@dataclass(frozen=True)
class _Sizes:
    """What [`Demonstrations.check_mdp`][] reads: the index ranges."""

    num_states: int
    num_actions: int


def _moves(demonstrations) -> tuple[Tensor, Tensor, Tensor]:
    """``(s_t, a_t, s_{t+1})`` of every step followed by another in its trajectory."""
    inside = demonstrations.mask[:, 1:]
    states = demonstrations.states[:, :-1][inside]
    if states.numel() == 0:
        raise DemonstrationError(
            "the demonstrations hold no moves (every trajectory has one step): transitions cannot be estimated"
        )
    return states, demonstrations.actions[:, :-1][inside], demonstrations.states[:, 1:][inside]


def _counts_estimate(states, actions, following, S, A, smoothing, unobserved) -> TransitionEstimate:
    counts = torch.zeros(S * A * S, dtype=torch.float64)
    counts.index_add_(0, (states * A + actions) * S + following, torch.ones(states.shape[0], dtype=torch.float64))
    counts = counts.view(S, A, S)
    totals = counts.sum(-1, keepdim=True)
    transitions = (counts + smoothing) / (totals + smoothing * S)
    never = (totals[..., 0] == 0) if smoothing == 0 else torch.zeros(S, A, dtype=torch.bool)
    if never.any():
        if unobserved == "error":
            s, a = (int(i) for i in never.nonzero()[0])
            raise DemonstrationError(
                f"state {s} under action {a} is never left in the data ({int(never.sum())} such pairs), so its "
                "transitions have no estimate; pass smoothing > 0, unobserved='stay' (right for an absorbing "
                "terminal state, which episodic logs never leave), or form='increments'"
            )
        transitions[never] = torch.eye(S, dtype=torch.float64)[never.nonzero()[:, 0]]
    observed = counts > 0
    log_likelihood = float((counts[observed] * transitions[observed].log()).sum())
    return TransitionEstimate(transitions, counts, None, int(states.shape[0]), log_likelihood, "counts")


def _increments_estimate(states, actions, following, S, A, resets, max_increment) -> TransitionEstimate:
    base = states.clone()
    for action, target in resets.items():
        base[actions == action] = target
    increments = following - base
    if (increments < 0).any():
        k = int((increments < 0).nonzero()[0, 0])
        raise DemonstrationError(
            f"move {k} goes down, from state {int(states[k])} to {int(following[k])} under action {int(actions[k])}: "
            "the increment form needs states that only rise; pass resets={action: state} for actions that reset"
        )
    largest = int(increments.max())
    J = largest if max_increment is None else int(max_increment)
    if J < largest:
        raise ArgumentError(f"max_increment = {J} is below the largest observed increment, {largest}")
    counts = torch.bincount(increments, minlength=J + 1).to(torch.float64)
    probabilities = counts / counts.sum()
    transitions = increment_transitions(probabilities, S, A, resets=resets)
    observed = counts > 0
    log_likelihood = float((counts[observed] * probabilities[observed].log()).sum())
    return TransitionEstimate(transitions, counts, probabilities, int(states.shape[0]), log_likelihood, "increments")


def increment_transitions(
    probabilities, num_states: int, num_actions: int, *, resets: Mapping[int, int] | None = None
) -> Tensor:
    """The ``(S, A, S)`` transitions of the increment form for given ``p_j`` (e.g. a paper's own).

    Args:
        probabilities (Tensor | Sequence[float]): ``(J + 1,)`` probabilities of moving up by
            ``j = 0..J`` states; they must sum to 1.
        num_states: S.
        num_actions: A.
        resets: Actions that move the state to a fixed base before the increment.

    Returns:
        ``(S, A, S)`` float64 transitions; moves past the last state stay in it.

    Raises:
        ArgumentError: Probabilities that are not a finite non-negative vector summing to 1, or a
            reset outside the sizes.
    """
    p = torch.as_tensor(probabilities, dtype=torch.float64)
    if p.dim() != 1 or p.numel() == 0 or not bool(torch.isfinite(p).all()) or bool((p < 0).any()):
        raise ArgumentError(f"probabilities must be a non-empty 1-D vector of finite values >= 0; got {p.tolist()}")
    if abs(float(p.sum()) - 1.0) > 1e-12:
        raise ArgumentError(f"probabilities must sum to 1; they sum to {float(p.sum())!r}")
    resets = _checked_resets(resets, num_states, num_actions)
    S, A = num_states, num_actions
    transitions = torch.zeros(S, A, S, dtype=torch.float64)
    rows = torch.arange(S)
    for action in range(A):
        starts = torch.full((S,), resets[action]) if action in resets else rows
        for j in range(p.numel()):
            # distinct rows per j, so the in-place add never collides
            transitions[rows, action, (starts + j).clamp(max=S - 1)] += p[j]
    return transitions


def _checked_resets(resets, num_states: int, num_actions: int) -> dict[int, int]:
    """``resets`` as ``{action: state}`` of Python ints, each checked, once for every use.

    A key or value that is not an integer (``'1'``, ``1.5``, ``True``) is refused rather than
    converted: the estimate and the transitions built from it must read the same resets.
    """
    if resets is None:
        return {}
    if not isinstance(resets, Mapping):
        raise ArgumentError(f"resets must be a mapping {{action: state}}; got {type(resets).__name__}")
    checked = {}
    for action, base in resets.items():
        action_int = check_int(action, f"resets key {action!r}", minimum=0)
        base_int = check_int(base, f"resets[{action!r}]", minimum=0)
        if action_int >= num_actions or base_int >= num_states:
            raise ArgumentError(
                f"resets maps action {action_int} to state {base_int}; "
                f"both must lie in [0, {num_actions}) and [0, {num_states})"
            )
        checked[action_int] = base_int
    return checked
