"""Run directories ``runs/<experiment>/<env>/<algorithm>/seed<k>/`` with atomic result files."""

from __future__ import annotations

import json
import os

from torch_mapirl.atomic import atomic_write_csv, atomic_write_text

__all__ = ["RunDirectory"]


class RunDirectory:
    """One run's folder: TensorBoard events, ``config.json``, ``metrics.csv``, ``summary.json``.

    Args:
        root: The runs root (``runs``).
        experiment: Experiment name.
        env: Environment name, e.g. ``gridworld24x24-d36``.
        algorithm: e.g. ``MAP-B-G``.
        seed: The training-set seed.
    """

    def __init__(self, root: str, experiment: str, env: str, algorithm: str, seed: int) -> None:
        self.path = os.path.join(root, experiment, env, algorithm, f"seed{seed}")
        os.makedirs(self.path, exist_ok=True)
        self.rows: list[dict] = []

    def file(self, name: str) -> str:
        """The path of ``name`` inside the run folder."""
        return os.path.join(self.path, name)

    def write_json(self, name: str, payload: dict) -> None:
        """Write ``payload`` to ``name`` as indented, key-sorted JSON, atomically."""
        atomic_write_text(self.file(name), json.dumps(payload, indent=2, sort_keys=True) + "\n")

    def add_metrics(self, row: dict) -> None:
        """Append one row of per-step metrics (flushed by :meth:`write_metrics`)."""
        self.rows.append(row)

    def write_metrics(self) -> None:
        """Write the rows added so far to ``metrics.csv``, atomically (columns in first-seen order)."""
        columns: list[str] = []
        for row in self.rows:
            columns.extend(key for key in row if key not in columns)
        atomic_write_csv(self.file("metrics.csv"), self.rows, columns)
