"""Run directories ``runs/<experiment>/<env>/<algorithm>/<name>/`` with atomic result files.

Runs never collide: every run claims a folder of its own. Its name is ``seed<k>`` (or
``<run_name>-seed<k>`` with a chosen name); when that folder is taken, an unnamed run gets the
next free ``_2``, ``_3``, … (as stable-baselines3 numbers its runs), so a rerun with other
settings never overlays its TensorBoard events on an earlier run's or overwrites its
``config.json``, ``metrics.csv`` and ``summary.json``. A named run refuses a taken folder unless
``overwrite=True``, which empties it first. The folder is claimed with an exclusive
``mkdir``, so two runs started at once cannot get the same one.
"""

from __future__ import annotations

import json
import os
import shutil

from torch_mapirl._atomic import atomic_write_csv, atomic_write_text
from torch_mapirl.errors import ArgumentError

__all__ = ["RunDirectory"]


class RunDirectory:
    """One run's folder: TensorBoard events, ``config.json``, ``metrics.csv``, ``summary.json``.

    Args:
        root: The runs root (``runs``).
        experiment: Experiment name.
        env: Environment name, e.g. ``gridworld24x24-d36``.
        algorithm: e.g. ``MAP-B-G``.
        seed: The training-set seed.
        run_name: A chosen name; the folder is ``<run_name>-seed<k>``.
        overwrite: Reuse a taken folder, emptied first (a named run refuses one otherwise; an
            unnamed run takes the next free increment).

    Raises:
        ArgumentError: ``run_name`` is empty or holds a path separator, or a named run's folder
            is taken and ``overwrite`` is false.
    """

    def __init__(
        self,
        root: str,
        experiment: str,
        env: str,
        algorithm: str,
        seed: int,
        *,
        run_name: str | None = None,
        overwrite: bool = False,
    ) -> None:
        if run_name is not None and (not run_name or os.sep in run_name or run_name in (".", "..")):
            raise ArgumentError(f"run_name must be a plain folder name; got {run_name!r}")
        parent = os.path.join(root, experiment, env, algorithm)
        os.makedirs(parent, exist_ok=True)
        name = f"seed{seed}" if run_name is None else f"{run_name}-seed{seed}"
        self.path = _claim(parent, name, named=run_name is not None, overwrite=overwrite)
        self.rows: list[dict] = []

    def file(self, name: str) -> str:
        """The path of ``name`` inside the run folder."""
        return os.path.join(self.path, name)

    def write_json(self, name: str, payload: dict) -> None:
        """Write ``payload`` to ``name`` as indented, key-sorted JSON, atomically."""
        atomic_write_text(self.file(name), json.dumps(payload, indent=2, sort_keys=True) + "\n")

    def add_metrics(self, row: dict) -> None:
        """Append one row of per-step metrics (flushed by [`write_metrics`][])."""
        self.rows.append(row)

    def write_metrics(self) -> None:
        """Write the rows added so far to ``metrics.csv``, atomically (columns in first-seen order)."""
        columns: list[str] = []
        for row in self.rows:
            columns.extend(key for key in row if key not in columns)
        atomic_write_csv(self.file("metrics.csv"), self.rows, columns)


def _claim(parent: str, name: str, *, named: bool, overwrite: bool) -> str:
    """Create and return a folder of ``parent`` for this run (see the module docstring)."""
    path = os.path.join(parent, name)
    if overwrite and os.path.isdir(path):
        shutil.rmtree(path)
    try:
        os.mkdir(path)
        return path
    except FileExistsError:
        if named:
            raise ArgumentError(
                f"run folder {path!r} exists: choose another run name, or pass overwrite (--overwrite) to replace it"
            ) from None
    number = 2
    while True:
        try:
            os.mkdir(f"{path}_{number}")
            return f"{path}_{number}"
        except FileExistsError:
            number += 1
