"""The [`Demonstrations`][] container: validated, padded state-action trajectories.

The container holds the data and checks it; sampling (`rollout`),
statistics (`statistics`) and the file format
(`serialize`) live in their own modules, and the methods of the same
names here only delegate to them.
"""

from __future__ import annotations

import os

import torch
from torch import Tensor

from torch_mapirl.data import _packing as packing
from torch_mapirl.data import _panel as panel
from torch_mapirl.data import _rollout as rollout
from torch_mapirl.data import _serialize as serialize
from torch_mapirl.data import _statistics as statistics
from torch_mapirl.errors import DemonstrationError
from torch_mapirl.mdp import TabularMDP

__all__ = ["Demonstrations"]


class Demonstrations:
    """M state-action trajectories of equal or ragged lengths.

    Args:
        states (Tensor | Sequence[Sequence[int]]): ``(M, H)`` integer tensor, or a sequence of M 1-D
            integer sequences.
        actions (Tensor | Sequence[Sequence[int]]): Same layout as ``states``; ``actions[m][h]`` is taken
            in ``states[m][h]``.
        lengths (Tensor | None): Optional ``(M,)`` integer lengths for padded ``(M, H)`` tensors: trajectory
            ``m`` is then ``states[m, :lengths[m]]`` and entries past it are ignored. Without it,
            every row of a tensor is a full trajectory.
        units (Tensor | Sequence[int] | None): Optional ``(M,)`` unit index of each trajectory
            (integers ≥ 0): the pieces of one panel unit that a gap split apart share one, and a
            covariance clustered by unit adds their scores (``from_table`` sets it). Default:
            each trajectory its own unit.

    Raises:
        DemonstrationError: No trajectories, an empty trajectory, mismatched states/actions,
            non-integer dtype, negative indices, or ``lengths`` that are not M integers in
            ``[1, H]`` for tensors, or ``units`` that are not M integers ≥ 0. Ranges against an
            MDP are checked by [`check_mdp`][] and by every statistic.

    Attributes:
        states: ``(M, H_max)`` int64, padded with 0 past each trajectory's length.
        actions: ``(M, H_max)`` int64, padded likewise.
        lengths: ``(M,)`` int64 trajectory lengths.
        mask: ``(M, H_max)`` bool, true at the real (unpadded) steps.
        units: ``(M,)`` int64 unit index of each trajectory.
        table_rows: ``(M, H_max)`` int64 row of the source table of each step (−1 past a
            trajectory's end) for demonstrations made by ``from_table``, else ``None``; errors
            about an entry name its row.
    """

    def __init__(self, states, actions, *, lengths=None, units=None) -> None:
        self.states, self.lengths = packing.pack(states, "states", lengths)
        self.actions, action_lengths = packing.pack(actions, "actions", lengths)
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
        self.units = panel.checked_units(units, self.num_trajectories, self.states.device)
        self.table_rows: Tensor | None = None

    # ------------------------------------------------------------------ basic views
    @property
    def num_units(self) -> int:
        """The number of distinct units (panel units; trajectories when none were given)."""
        return int(torch.unique(self.units).numel())

    @property
    def num_trajectories(self) -> int:
        """M, the number of trajectories."""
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
        """M, the number of trajectories."""
        return self.num_trajectories

    def __getitem__(self, index: int) -> tuple[Tensor, Tensor]:
        """One trajectory.

        Args:
            index: Trajectory number.

        Returns:
            ``(states, actions)``, 1-D tensors of the trajectory's own length.
        """
        length = int(self.lengths[index])
        return self.states[index, :length], self.actions[index, :length]

    def __repr__(self) -> str:
        """``Demonstrations(M trajectories, length H)``, or the length range when ragged."""
        lengths = (
            f"lengths {int(self.lengths.min())}..{int(self.lengths.max())}"
            if self.is_ragged
            else f"length {int(self.lengths[0])}"
        )
        return f"Demonstrations({self.num_trajectories} trajectories, {lengths})"

    def to(self, device: torch.device | str) -> Demonstrations:
        """A copy on ``device``, built (and re-checked) by the constructor from the padded tensors.

        Args:
            device: Target device.

        Returns:
            New demonstrations of the same class holding the same trajectories.
        """
        moved = type(self)(
            self.states.to(device), self.actions.to(device), lengths=self.lengths, units=self.units.to(device)
        )
        moved.table_rows = None if self.table_rows is None else self.table_rows.to(device)
        return moved

    def check_mdp(self, mdp: TabularMDP) -> None:
        """Check every state and action index against the MDP's range.

        Args:
            mdp: The MDP the data should come from.

        Raises:
            DemonstrationError: The first index (in row-major order) outside ``[0, S)`` or ``[0, A)``.
        """
        for name, data, limit in (
            ("states", self.states, mdp.num_states),
            ("actions", self.actions, mdp.num_actions),
        ):
            bad = ((data >= limit) & self.mask).nonzero()
            if bad.shape[0]:
                m, h = (int(i) for i in bad[0])
                row = "" if self.table_rows is None else f" (table row {int(self.table_rows[m, h])})"
                raise DemonstrationError(
                    f"{name}[{m}, {h}]{row} = {int(data[m, h])} is outside [0, {limit}) for this MDP"
                )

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
        terminal: Tensor | None = None,
    ) -> Demonstrations:
        """Roll out a policy in the exact model: ``s_1 ∼ α``, ``a_h ∼ π(s_h)``, ``s_{h+1} ∼ T``.

        Dense and sparse MDPs draw the same trajectories from the same generator state; see
        `sample_trajectories`.

        Args:
            mdp: The MDP (its ``initial`` is α unless ``initial`` is given).
            policy: Deterministic ``(S,)`` actions or stochastic ``(S, A)`` probabilities.
            num_trajectories: M ≥ 1.
            horizon: H ≥ 1 steps per trajectory.
            generator: A ``torch.Generator`` or an int seed; the only source of randomness.
            initial: Optional start distribution overriding ``mdp.initial``.
            terminal: Optional ``(S,)`` bool mask of terminal states (``to_tabular_mdp``'s
                ``terminal``): a trajectory ends with the step that enters one, so the data
                hold no idling in absorbing states (ragged lengths ≤ H).

        Returns:
            ``(M, H)`` demonstrations (ragged with ``terminal``) on the generator's device.

        Raises:
            DemonstrationError: ``num_trajectories`` or ``horizon`` is not an int ≥ 1, or
                ``generator`` is neither a generator nor an int.
            ArgumentError: The policy does not fit the MDP.
        """
        states, actions, lengths = rollout.sample_trajectories(
            mdp, policy, num_trajectories, horizon, generator, initial=initial, terminal=terminal
        )
        return cls(states, actions, lengths=lengths)

    @classmethod
    def from_pairs(cls, states, actions) -> Demonstrations:
        """Observed (state, action) pairs with no trajectories: one one-step trajectory per pair.

        Count-based likelihoods (Boltzmann, soft choice) read such data exactly as trajectories;
        see `from_pairs`.

        Args:
            states (Tensor | numpy.ndarray | Sequence[int]): ``(N,)`` integer states.
            actions (Tensor | numpy.ndarray | Sequence[int]): ``(N,)`` integer actions.

        Returns:
            N trajectories of length 1.
        """
        return panel.from_pairs(cls, states, actions)

    @classmethod
    def from_table(
        cls,
        table,
        *,
        state: str = "state",
        action: str = "action",
        unit: str | None = "id",
        period: str | None = "period",
    ) -> Demonstrations:
        """Trajectories from a long panel table (a pandas DataFrame or a dict of columns).

        One trajectory per unit and run of consecutive periods; see
        `from_table` for the rules and errors.

        Args:
            table (pandas.DataFrame | Mapping[str, Sequence]): One row per unit and period.
            state: The state column.
            action: The action column.
            unit: The unit-id column (``None``: one unit).
            period: The period column (``None``: the rows' order).

        Returns:
            The trajectories, in sorted unit order.
        """
        return panel.from_table(cls, table, state=state, action=action, unit=unit, period=period)

    # ------------------------------------------------------------------ statistics
    def counts(self, mdp: TabularMDP) -> Tensor:
        """``n(s, a)``: ``(S, A)`` visit counts in the MDP's dtype (`statistics.counts`).

        Args:
            mdp: The MDP (range check, dtype and device).

        Returns:
            ``(S, A)`` counts.
        """
        return statistics.counts(self, mdp)

    def empirical_policy(self, mdp: TabularMDP) -> Tensor:
        """``π̂_E``: action frequencies per state, all-zero rows at unvisited states.

        Args:
            mdp: The MDP (range check, dtype and device).

        Returns:
            ``(S, A)`` frequencies.
        """
        return statistics.empirical_policy(self, mdp)

    def visitation(self, mdp: TabularMDP) -> Tensor:
        """``μ̂_E``: fraction of all steps spent in each state.

        Args:
            mdp: The MDP (range check, dtype and device).

        Returns:
            ``(S,)`` fractions summing to 1.
        """
        return statistics.visitation(self, mdp)

    def occupancy(self, mdp: TabularMDP, discount: float | None = None) -> Tensor:
        """``ρ̂_E``: discounted empirical state-action occupancy, normalized by M.

        Args:
            mdp: The MDP (range check, dtype, and γ unless ``discount`` is given).
            discount: Override of γ (1.0 gives counts / M).

        Returns:
            ``(S, A)`` occupancy.
        """
        return statistics.occupancy(self, mdp, discount)

    def feature_expectations(self, mdp: TabularMDP, discount: float | None = None) -> Tensor:
        """``Φᵀ ρ̂_E``: discounted empirical feature expectations.

        Args:
            mdp: The MDP, with features.
            discount: Override of γ.

        Returns:
            ``(K,)`` feature expectations.
        """
        return statistics.feature_expectations(self, mdp, discount)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write to ``path`` atomically (temp file + rename); loadable with ``weights_only=True``.

        Args:
            path: Destination file (format: `_serialize`).
        """
        serialize.save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Demonstrations:
        """Read demonstrations written by [`save`][] (``torch.load(weights_only=True)``).

        Args:
            path: A file written by [`save`][].

        Returns:
            The demonstrations, on the CPU.

        Raises:
            FileNotFoundError: The file does not exist.
            FileFormatError: The file is empty, damaged, of another kind or version, or lacks
                an entry.
            DemonstrationError: It holds invalid trajectories (the file is named).
        """
        states, actions, lengths, units = serialize.load_padded(path)
        try:
            return cls(states, actions, lengths=lengths, units=units)
        except DemonstrationError as error:
            raise DemonstrationError(f"demonstrations file {os.fspath(path)!r} holds invalid data: {error}") from error
