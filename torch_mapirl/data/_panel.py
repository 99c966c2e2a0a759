"""Demonstrations from the forms observed choices come in: bare pairs and long panel tables.

A panel is one row per unit and period (a bus-month, a patient-day) with the unit's id, the
period, the state and the action taken. [`from_table`][] sorts it, splits it into one
trajectory per unit and period run, and checks every entry. [`from_pairs`][] takes
(state, action) pairs with no order: each pair becomes a one-step trajectory, which every
count-based statistic (and so the Boltzmann and soft-choice likelihoods) reads correctly; the
trajectory-based ones (MaxEnt's occupancy, transition estimates) then see no moves.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import DemonstrationError

if TYPE_CHECKING:  # pragma: no cover
    from torch_mapirl.data._types import Demonstrations

__all__ = ["from_pairs", "from_table", "panel_columns", "checked_units"]


def from_pairs(cls: type[Demonstrations], states, actions) -> Demonstrations:
    """One-step trajectories, one per observed (state, action) pair.

    Args:
        cls: The [`Demonstrations`][] class to build.
        states (Tensor | numpy.ndarray | Sequence[int]): ``(N,)`` integer states.
        actions (Tensor | numpy.ndarray | Sequence[int]): ``(N,)`` integer actions, ``actions[n]``
            taken in ``states[n]``.

    Returns:
        N trajectories of length 1.

    Raises:
        DemonstrationError: Not two 1-D integer sequences of the same length ≥ 1, or a negative entry.
    """
    states = _integer_column(states, "states")
    actions = _integer_column(actions, "actions")
    if states.shape != actions.shape:
        raise DemonstrationError(
            f"states and actions must hold the same number of pairs; got {states.shape[0]} and {actions.shape[0]}"
        )
    return cls(torch.from_numpy(states)[:, None], torch.from_numpy(actions)[:, None])


def from_table(
    cls: type[Demonstrations],
    table,
    *,
    state: str = "state",
    action: str = "action",
    unit: str | None = "id",
    period: str | None = "period",
) -> Demonstrations:
    """Trajectories from a long panel table: one row per unit and period.

    Rows are ordered by ``(unit, period)``; each unit's rows become one trajectory, split where
    its periods skip (a missing period means the move between them was not observed, so the
    pieces are separate trajectories). Without ``unit`` the table is one unit; without
    ``period`` each unit's rows are taken in their given order (also when they interleave with
    another unit's rows) and form one trajectory.

    Args:
        cls: The [`Demonstrations`][] class to build.
        table (pandas.DataFrame | Mapping[str, Sequence]): One row per unit and period.
        state: The column of integer states.
        action: The column of integer actions.
        unit: The column of unit ids (any sortable values), or ``None``.
        period: The column of integer periods, or ``None``.

    Returns:
        One trajectory per unit and run of consecutive periods, in sorted unit order.

    Raises:
        DemonstrationError: A missing column, columns of different lengths, non-integer or
            negative states, actions or periods, an empty table, or a period repeated within a unit
            (the first offending row is named, counted in the table's own order).
    """
    states, actions, units, periods = panel_columns(table, state=state, action=action, unit=unit, period=period)
    order = np.lexsort((periods, units))
    states, actions, units, periods = states[order], actions[order], units[order], periods[order]
    same_unit = units[1:] == units[:-1]
    repeated = same_unit & (periods[1:] == periods[:-1])
    if repeated.any():
        k = int(np.argmax(repeated)) + 1
        raise DemonstrationError(
            f"{period!r} repeats within a unit: table rows {int(order[k - 1])} and {int(order[k])} are both "
            f"{unit!r} = {units[k]!r}, {period!r} = {int(periods[k])}"
        )
    breaks = ~(same_unit & (periods[1:] == periods[:-1] + 1))
    starts = np.concatenate([[0], np.nonzero(breaks)[0] + 1, [len(states)]])
    runs = list(zip(starts[:-1], starts[1:], strict=True))
    _, unit_index = np.unique(units, return_inverse=True)  # the pieces of a unit split at a gap share it
    demonstrations = cls(
        [torch.from_numpy(states[a:b]) for a, b in runs],
        [torch.from_numpy(actions[a:b]) for a, b in runs],
        units=torch.from_numpy(unit_index.reshape(-1)[starts[:-1]].astype(np.int64)),
    )
    rows = torch.full(tuple(demonstrations.states.shape), -1, dtype=torch.int64)
    for m, (a, b) in enumerate(runs):  # each step's row in the table as given, for messages
        rows[m, : b - a] = torch.from_numpy(order[a:b].astype(np.int64))
    demonstrations.table_rows = rows
    return demonstrations


def panel_columns(table, *, state: str, action: str, unit: str | None, period: str | None):
    """``(states, actions, units, periods)`` as NumPy arrays, each checked (see [`from_table`][])."""
    columns = _columns(table)
    names = {"state": state, "action": action, "unit": unit, "period": period}
    given = [(role, name) for role, name in names.items() if name is not None]
    for i, (role, name) in enumerate(given):
        for other, other_name in given[:i]:
            if name == other_name:
                raise DemonstrationError(f"{other} and {role} name the same column {name!r}; each role needs its own")
    for role, name in names.items():
        if name is not None and name not in columns:
            raise DemonstrationError(
                f"the table has no {role} column {name!r}; its columns are {sorted(map(str, columns))} "
                f"(pass {role}='<column>')"
            )
    states = _integer_column(columns[state], f"column {state!r}")
    actions = _integer_column(columns[action], f"column {action!r}")
    size = states.shape[0]
    units = np.zeros(size, dtype=np.int64) if unit is None else _unit_column(columns[unit], f"column {unit!r}")
    periods = _given_order(units) if period is None else _integer_column(columns[period], f"column {period!r}")
    for name, values in ((action, actions), (unit, units), (period, periods)):
        if values.shape != (size,):
            raise DemonstrationError(
                f"column {name!r} has {values.shape[0] if values.ndim else 0} rows but column {state!r} has {size}"
            )
    return states, actions, units, periods


def checked_units(units, count: int, device) -> Tensor:
    """``units`` as an ``(M,)`` int64 tensor of integers ≥ 0, or ``arange(M)`` when ``None``."""
    if units is None:
        return torch.arange(count, device=device)
    tensor = torch.as_tensor(units)
    if tensor.dtype in (torch.bool,) or tensor.is_floating_point() or tensor.is_complex():
        raise DemonstrationError(f"units must be integers; got dtype {tensor.dtype}")
    if tuple(tensor.shape) != (count,):
        raise DemonstrationError(
            f"units must hold one index per trajectory, shape ({count},); got {tuple(tensor.shape)}"
        )
    negative = (tensor < 0).nonzero()
    if negative.shape[0]:
        m = int(negative[0, 0])
        raise DemonstrationError(f"units[{m}] = {int(tensor[m])} is negative; unit indices must be >= 0")
    return tensor.to(device=device, dtype=torch.int64)


def _one_dimensional(values, name: str) -> np.ndarray:
    """A column (array, sequence or tensor) as a 1-D NumPy array, or the error that names its shape."""
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    array = np.asarray(values)
    if array.ndim != 1:
        raise DemonstrationError(f"{name} must be 1-D; got shape {array.shape}")
    return array


def _unit_column(values, name: str) -> np.ndarray:
    """Unit ids as a 1-D array of orderable values, refusing a missing id (``None``, NaN)."""
    array = _one_dimensional(values, name)
    if array.dtype.kind in "fc" or array.dtype == object:
        missing = np.array([v is None or (isinstance(v, float) and v != v) for v in array.tolist()], dtype=bool)
        if missing.any():
            k = int(np.argmax(missing))
            raise DemonstrationError(f"{name}[{k}] = {array.tolist()[k]!r}: every row needs a unit id")
    try:
        np.argsort(array, kind="stable")
    except TypeError as error:
        raise DemonstrationError(f"{name} holds ids that cannot be ordered together ({error})") from error
    return array


def _given_order(units: np.ndarray) -> np.ndarray:
    """Each row's place among its own unit's rows, in the table's order: the periods when none are given.

    (A running row number would split a unit whose rows interleave with another unit's.)
    """
    order = np.argsort(units, kind="stable")
    grouped = units[order]
    first = np.concatenate([[True], grouped[1:] != grouped[:-1]]) if grouped.size else np.zeros(0, dtype=bool)
    start = np.maximum.accumulate(np.where(first, np.arange(grouped.size), 0)) if grouped.size else first
    periods = np.empty(units.shape[0], dtype=np.int64)
    periods[order] = np.arange(grouped.size) - start
    return periods


def _columns(table) -> Mapping:
    if isinstance(table, Mapping):
        return table
    if hasattr(table, "columns") and hasattr(table, "__getitem__"):  # a pandas DataFrame, without importing pandas
        return {name: table[name].to_numpy() for name in table.columns}
    raise DemonstrationError(
        f"table must be a pandas DataFrame or a mapping of column name to values; got {type(table).__name__}"
    )


def _integer_column(values, name: str) -> np.ndarray:
    """``values`` as a 1-D int64 array, refusing floats with a fraction, NaN, negatives and emptiness."""
    array = _one_dimensional(values, name)
    if array.size == 0:
        raise DemonstrationError(f"{name} is empty; at least one observation is needed")
    if array.dtype.kind == "f":
        bad = ~np.isfinite(array) | (array != np.round(array))
        if bad.any():
            k = int(np.argmax(bad))
            raise DemonstrationError(f"{name}[{k}] = {float(array[k])!r} is not an integer")
    elif array.dtype.kind not in "iub":
        raise DemonstrationError(f"{name} must hold integers; got dtype {array.dtype}")
    too_large = array > np.iinfo(np.int64).max if array.dtype.kind in "uf" else np.zeros(array.shape, dtype=bool)
    if too_large.any():
        k = int(np.argmax(too_large))
        raise DemonstrationError(f"{name}[{k}] = {array[k]!r} is too large for an index (past 2**63 - 1)")
    array = array.astype(np.int64)
    negative = array < 0
    if negative.any():
        k = int(np.argmax(negative))
        raise DemonstrationError(f"{name}[{k}] = {int(array[k])} is negative")
    return array
