r"""Expert demonstrations: trajectories, seeded sampling and the empirical statistics of SPEC §1.

For M trajectories with steps ``h = 1..H_m``:

* counts ``n(s, a) = Σ_m Σ_h 1[(s_h^m, a_h^m) = (s, a)]`` — every step counts (SPEC §9.7);
* empirical policy ``π̂_E(s, a) = n(s, a) / Σ_b n(s, b)``, 0 at unvisited states;
* visitation ``μ̂_E(s) = Σ_a n(s, a) / Σ_m H_m`` (= MH for equal lengths);
* discounted occupancy ``ρ̂_E(s, a) = (1/M) Σ_m Σ_h γ^{h−1} 1[...]``, so ``V̂^E(R) = Σ ρ̂_E R``;
* feature expectations ``Φᵀ ρ̂_E`` (the authors' ``featExp``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import torch
from torch import Tensor

from torch_mapirl._io import atomic_torch_save
from torch_mapirl.errors import ArgumentError, DemonstrationError
from torch_mapirl.mdp._checks import check_policy
from torch_mapirl.mdp.tabular import TabularMDP
from torch_mapirl.mdp.validation import check_initial

__all__ = ["Demonstrations"]

_FORMAT = "torch_mapirl.Demonstrations"
_VERSION = 1
_INTEGER_DTYPES = (torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8)


class Demonstrations:
    """M state-action trajectories of equal or ragged lengths.

    Args:
        states: ``(M, H)`` integer tensor, or a sequence of M 1-D integer sequences.
        actions: Same layout as ``states``; ``actions[m][h]`` is taken in ``states[m][h]``.

    Raises:
        DemonstrationError: No trajectories, an empty trajectory, mismatched states/actions,
            non-integer dtype or negative indices. Ranges against an MDP are checked by
            :meth:`check_mdp` and by every statistic.

    Attributes:
        states: ``(M, H_max)`` int64, padded with 0 past each trajectory's length.
        actions: ``(M, H_max)`` int64, padded likewise.
        lengths: ``(M,)`` int64 trajectory lengths.
    """

    def __init__(self, states, actions) -> None:
        self.states, self.lengths = _pack(states, "states")
        self.actions, action_lengths = _pack(actions, "actions")
        if self.states.shape[0] != self.actions.shape[0]:
            raise DemonstrationError(
                f"states and actions must hold the same number of trajectories; "
                f"got {self.states.shape[0]} and {self.actions.shape[0]}"
            )
        mismatch = (self.lengths != action_lengths).nonzero()
        if mismatch.shape[0]:
            m = int(mismatch[0, 0])
            raise DemonstrationError(
                f"trajectory {m} has {int(self.lengths[m])} states but {int(action_lengths[m])} actions"
            )
        self.mask = torch.arange(self.states.shape[1], device=self.states.device) < self.lengths[:, None]

    # ------------------------------------------------------------------ basic views
    @property
    def num_trajectories(self) -> int:
        """M."""
        return int(self.states.shape[0])

    @property
    def total_steps(self) -> int:
        """Σ_m H_m, the number of state-action pairs."""
        return int(self.lengths.sum())

    @property
    def is_ragged(self) -> bool:
        """Whether trajectory lengths differ."""
        return bool((self.lengths != self.lengths[0]).any())

    def __len__(self) -> int:
        return self.num_trajectories

    def __getitem__(self, index: int) -> tuple[Tensor, Tensor]:
        """Trajectory ``index`` as ``(states, actions)`` 1-D tensors of its own length."""
        length = int(self.lengths[index])
        return self.states[index, :length], self.actions[index, :length]

    def __repr__(self) -> str:
        lengths = (
            f"lengths {int(self.lengths.min())}..{int(self.lengths.max())}"
            if self.is_ragged
            else f"length {int(self.lengths[0])}"
        )
        return f"Demonstrations({self.num_trajectories} trajectories, {lengths})"

    def to(self, device: torch.device | str) -> Demonstrations:
        """A copy on ``device``."""
        out = Demonstrations.__new__(Demonstrations)
        out.states, out.actions = self.states.to(device), self.actions.to(device)
        out.lengths, out.mask = self.lengths.to(device), self.mask.to(device)
        return out

    # ------------------------------------------------------------------ sampling
    @classmethod
    def sample(
        cls,
        mdp: TabularMDP,
        policy: Tensor,
        num_trajectories: int,
        horizon: int,
        generator: torch.Generator | int,
        *,
        initial: Tensor | None = None,
    ) -> Demonstrations:
        """Roll out a policy in the exact model: ``s_1 ∼ α``, ``a_h ∼ π(s_h)``, ``s_{h+1} ∼ T``.

        Dense and sparse MDPs draw the same trajectories from the same generator state.

        Args:
            mdp: The MDP (its ``initial`` is α unless ``initial`` is given).
            policy: Deterministic ``(S,)`` actions or stochastic ``(S, A)`` probabilities.
            num_trajectories: M ≥ 1.
            horizon: H ≥ 1 steps per trajectory.
            generator: A ``torch.Generator`` or an int seed; the only source of randomness.
            initial: Optional start distribution overriding ``mdp.initial``.

        Returns:
            ``(M, H)`` demonstrations.
        """
        for name, value in (("num_trajectories", num_trajectories), ("horizon", horizon)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise DemonstrationError(f"{name} must be a positive int; got {value!r}")
        if isinstance(generator, int) and not isinstance(generator, bool):
            generator = torch.Generator().manual_seed(generator)
        if not isinstance(generator, torch.Generator):
            raise DemonstrationError(
                f"generator must be a torch.Generator or an int seed; got {type(generator).__name__}"
            )
        device = generator.device
        model = mdp.to(device=device)
        policy, deterministic = check_policy(model, policy)
        start = model.initial if initial is None else check_initial(initial, model.num_states, model.dtype, device)
        values, columns = _padded_rows(model)
        S = model.num_states
        draw = lambda: torch.rand(num_trajectories, generator=generator, dtype=torch.float64, device=device)
        state = _categorical(start.expand(num_trajectories, S), draw())
        states, actions = [], []
        for _ in range(horizon):
            if deterministic:
                action = policy[state]
            else:
                action = _categorical(policy[state], draw())
            states.append(state)
            actions.append(action)
            rows = action * S + state
            state = columns[rows, _categorical(values[rows], draw())]
        return cls(torch.stack(states, 1), torch.stack(actions, 1))

    # ------------------------------------------------------------------ statistics
    def check_mdp(self, mdp: TabularMDP) -> None:
        """Raise unless every state and action index is within the MDP's range."""
        for name, data, limit in (
            ("states", self.states, mdp.num_states),
            ("actions", self.actions, mdp.num_actions),
        ):
            bad = ((data >= limit) & self.mask).nonzero()
            if bad.shape[0]:
                m, h = (int(i) for i in bad[0])
                raise DemonstrationError(
                    f"{name}[{m}, {h}] = {int(data[m, h])} is outside [0, {limit}) for this MDP"
                )

    def counts(self, mdp: TabularMDP) -> Tensor:
        """``n(s, a)``: ``(S, A)`` visit counts in the MDP's dtype."""
        self.check_mdp(mdp)
        S, A = mdp.num_states, mdp.num_actions
        flat = (self.states * A + self.actions)[self.mask].to(mdp.device)
        return torch.bincount(flat, minlength=S * A).view(S, A).to(mdp.dtype)

    def empirical_policy(self, mdp: TabularMDP) -> Tensor:
        """``π̂_E``: ``(S, A)`` action frequencies per state, all-zero rows at unvisited states."""
        counts = self.counts(mdp)
        visits = counts.sum(1, keepdim=True)
        return torch.where(visits > 0, counts / visits.clamp_min(1), torch.zeros_like(counts))

    def visitation(self, mdp: TabularMDP) -> Tensor:
        """``μ̂_E``: ``(S,)`` fraction of all steps spent in each state (sums to 1)."""
        return self.counts(mdp).sum(1) / self.total_steps

    def occupancy(self, mdp: TabularMDP, discount: float | None = None) -> Tensor:
        """``ρ̂_E``: ``(S, A)`` discounted empirical occupancy, normalized by M.

        Args:
            mdp: The MDP (range check, dtype, and γ unless ``discount`` is given).
            discount: Override of γ (1.0 gives counts / M).
        """
        self.check_mdp(mdp)
        gamma = mdp.discount if discount is None else float(discount)
        S, A = mdp.num_states, mdp.num_actions
        steps = torch.arange(self.states.shape[1], device=mdp.device, dtype=mdp.dtype)
        weights = (gamma**steps).expand(self.num_trajectories, -1)[self.mask.to(mdp.device)]
        flat = (self.states * A + self.actions)[self.mask].to(mdp.device)
        total = torch.zeros(S * A, dtype=mdp.dtype, device=mdp.device)
        total.index_add_(0, flat, weights)
        return total.view(S, A) / self.num_trajectories

    def feature_expectations(self, mdp: TabularMDP, discount: float | None = None) -> Tensor:
        """``Φᵀ ρ̂_E``: ``(K,)`` discounted empirical feature expectations (SPEC §1)."""
        return mdp.feature_expectations(self.occupancy(mdp, discount))

    def horizon_steps(self, horizon: str | int) -> int | None:
        """Resolve a model-side horizon option against these data.

        Args:
            horizon: ``"match_data"`` (the longest trajectory's length, so that model feature
                counts are comparable with the data's), ``"infinite"`` or a positive int.

        Returns:
            The number of steps, or ``None`` for the infinite horizon.

        Raises:
            ArgumentError: Any other value.
        """
        if horizon == "match_data":
            return int(self.lengths.max())
        if horizon == "infinite":
            return None
        if isinstance(horizon, int) and not isinstance(horizon, bool) and horizon >= 1:
            return horizon
        raise ArgumentError(f"horizon must be 'match_data', 'infinite' or a positive int; got {horizon!r}")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write to ``path`` atomically (temp file + rename); loadable with ``weights_only=True``."""
        payload = {
            "format": _FORMAT,
            "version": _VERSION,
            "states": self.states.cpu(),
            "actions": self.actions.cpu(),
            "lengths": self.lengths.cpu(),
        }
        atomic_torch_save(payload, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Demonstrations:
        """Read demonstrations written by :meth:`save` (``torch.load(weights_only=True)``)."""
        payload = torch.load(path, weights_only=True)
        if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
            raise DemonstrationError(f"{path} does not hold torch_mapirl demonstrations")
        if payload.get("version") != _VERSION:
            raise DemonstrationError(f"{path} has format version {payload.get('version')}, expected {_VERSION}")
        lengths = payload["lengths"]
        states = [payload["states"][m, : int(n)] for m, n in enumerate(lengths)]
        actions = [payload["actions"][m, : int(n)] for m, n in enumerate(lengths)]
        return cls(states, actions)


def _pack(data, name: str) -> tuple[Tensor, Tensor]:
    """Validate trajectories and pad them into ``(M, H_max)`` int64 plus lengths."""
    if isinstance(data, Tensor):
        if data.dim() != 2:
            raise DemonstrationError(
                f"{name} must be a 2-D (M, H) tensor or a list of 1-D trajectories; "
                f"got shape {tuple(data.shape)}"
            )
        rows = list(data)
    elif isinstance(data, Sequence) and not isinstance(data, (str, bytes)):
        rows = [torch.as_tensor(row) for row in data]
    else:
        raise DemonstrationError(f"{name} must be a tensor or a sequence of trajectories; got {type(data).__name__}")
    if not rows:
        raise DemonstrationError(f"{name} must hold at least one trajectory; got none")
    for m, row in enumerate(rows):
        if row.dim() != 1:
            raise DemonstrationError(f"{name} trajectory {m} must be 1-D; got shape {tuple(row.shape)}")
        if row.numel() == 0:
            raise DemonstrationError(f"{name} trajectory {m} is empty; every trajectory needs >= 1 step")
        if row.dtype not in _INTEGER_DTYPES:
            raise DemonstrationError(f"{name} must hold integer indices; trajectory {m} has dtype {row.dtype}")
        negative = (row < 0).nonzero()
        if negative.shape[0]:
            h = int(negative[0, 0])
            raise DemonstrationError(f"{name}[{m}, {h}] = {int(row[h])} is negative")
    lengths = torch.tensor([row.numel() for row in rows], dtype=torch.int64)
    padded = torch.zeros(len(rows), int(lengths.max()), dtype=torch.int64, device=rows[0].device)
    for m, row in enumerate(rows):
        padded[m, : row.numel()] = row.to(torch.int64)
    return padded, lengths.to(padded.device)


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
