"""Resumable studies: a grid of fits, one result file each, on this machine or a Ray cluster.

Start here for a sweep of your own (β × prior × seed, ...): [`grid_tasks`][torch_mapirl.studies.grid_tasks]
turns a worker function and a grid into [`Task`][torch_mapirl.studies.Task] s,
[`run_tasks`][torch_mapirl.studies.run_tasks] runs the unfinished ones on the ``"processes"`` or
``"ray"`` backend (retries, progress, nothing left computing after the driver dies), and
[`sweep_rows`][torch_mapirl.studies.sweep_rows] reads the results back as flat rows.
[`RunDirectory`][torch_mapirl.studies.RunDirectory] gives one training run a folder of its own, and
[`add_study_arguments`][torch_mapirl.studies.add_study_arguments] /
[`run_study`][torch_mapirl.studies.run_study] give a script the shared command-line options, and
[`atomic_write_text`][torch_mapirl.studies.atomic_write_text] /
[`atomic_write_csv`][torch_mapirl.studies.atomic_write_csv] write a table of results all or nothing.

The processes backend needs ``pip install "torch_mapirl[studies]"`` (Pebble), the Ray backend
``pip install "torch_mapirl[ray]"``; each says so when it is missing.
"""

from torch_mapirl._atomic import atomic_write_csv, atomic_write_text
from torch_mapirl.studies._cli import (
    add_study_arguments,
    describe_backend,
    int_at_least,
    positive_float,
    positive_int,
    run_study,
)
from torch_mapirl.studies._runner import BACKENDS, Task, read_results, run_tasks
from torch_mapirl.studies._runs import RunDirectory
from torch_mapirl.studies._sweep import grid_tasks, sweep_rows

__all__ = [
    "Task",
    "run_tasks",
    "read_results",
    "BACKENDS",
    "grid_tasks",
    "sweep_rows",
    "RunDirectory",
    "add_study_arguments",
    "describe_backend",
    "run_study",
    "positive_int",
    "positive_float",
    "int_at_least",
    "atomic_write_text",
    "atomic_write_csv",
]
