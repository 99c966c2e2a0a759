"""One progress bar over a study's tasks, with an ETA from the durations of finished tasks.

tqdm's own estimate assumes every task costs the same and ignores that the longest start first;
this one divides the remaining tasks' total cost by the rate measured on finished ones
(seconds per unit of cost) and by the number of tasks running at once.
"""

from __future__ import annotations

import sys

__all__ = ["StudyProgress", "eta_seconds"]


def eta_seconds(spent: float, cost: float, remaining_cost: float, parallel: int) -> float | None:
    """Seconds left: ``remaining_cost × (spent / cost) / parallel``.

    Args:
        spent: Summed seconds of the finished tasks.
        cost: Their summed cost.
        remaining_cost: Summed cost of the tasks not finished.
        parallel: Tasks that run at once.

    Returns:
        The estimate, or ``None`` before any cost has finished.
    """
    if cost <= 0:
        return None
    return remaining_cost * spent / cost / max(1, parallel)


def _clock(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{seconds:02d}" if hours else f"{minutes:02d}:{seconds:02d}"


class StudyProgress:
    """A tqdm bar (when enabled and installed) that shows ``eta`` after each finished task.

    Args:
        costs: Cost of each task to run.
        enabled: Draw the bar; ``None`` draws it only on a terminal.
    """

    def __init__(self, costs: list[float], enabled: bool | None) -> None:
        self._remaining = float(sum(costs))
        self._spent = self._done_cost = 0.0  # running sums over finished tasks
        self._bar = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled and costs:
            try:
                from tqdm import tqdm
            except ImportError:  # tqdm is an optional extra
                return
            self._bar = tqdm(
                total=len(costs), unit="task", bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"
            )

    def task_done(self, cost: float, seconds: float, parallel: int) -> float | None:
        """Count one finished task; returns the new ETA in seconds (``None``: unknown)."""
        self._spent += seconds
        self._done_cost += cost
        self._remaining -= cost
        eta = eta_seconds(self._spent, self._done_cost, max(0.0, self._remaining), parallel)
        if self._bar is not None:
            self._bar.set_postfix_str(f"eta {_clock(eta)}" if eta is not None else "", refresh=False)
            self._bar.update(1)
        return eta

    def close(self) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
