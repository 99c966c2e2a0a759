"""The model-side horizon option of MaxEnt IRL and the feature-matching baselines.

MaxEnt IRL, MMP, MWAL and LP-IRL compare model feature counts with the demonstrations'; their
``horizon`` option says over how many steps the model side is counted, and this module resolves
it against the data.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torch_mapirl.errors import ArgumentError

if TYPE_CHECKING:
    from torch_mapirl.data import Demonstrations

__all__ = ["horizon_steps"]


def horizon_steps(demonstrations: Demonstrations, horizon: str | int) -> int | None:
    """Resolve a model-side horizon option against the demonstrations.

    Args:
        demonstrations: The expert data.
        horizon: ``"match_data"`` (the longest trajectory's length, so that model feature
            counts are comparable with the data's), ``"infinite"`` or a positive int.

    Returns:
        The number of steps, or ``None`` for the infinite horizon.

    Raises:
        ArgumentError: Any other value.
    """
    if horizon == "match_data":
        return int(demonstrations.lengths.max())
    if horizon == "infinite":
        return None
    if isinstance(horizon, int) and not isinstance(horizon, bool) and horizon >= 1:
        return horizon
    raise ArgumentError(f"horizon must be 'match_data', 'infinite' or a positive int; got {horizon!r}")
