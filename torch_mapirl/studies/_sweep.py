"""Your own grid of fits (β × prior × seed, …) as a resumable study on either backend.

[`grid_tasks`][] turns a worker function and a grid of argument values into one
[`Task`][torch_mapirl.studies.Task] per combination, each with its own result file
named after its values; [`run_tasks`][torch_mapirl.studies.run_tasks] runs them on this
machine or a Ray cluster; [`sweep_rows`][] reads the results back as flat rows, one per
combination, ready for a CSV or a DataFrame. docs/guide.md ("Studies on a cluster") walks
through one end to end.
"""

from __future__ import annotations

import itertools
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence

from torch_mapirl.errors import ArgumentError
from torch_mapirl.studies._runner import Task, read_results

__all__ = ["grid_tasks", "sweep_rows"]

_SAFE = re.compile(r"^[A-Za-z0-9_.+-]+$")


def _path_part(name: str, value) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ArgumentError(f"grid[{name!r}] values must be str, int or float (they name files), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ArgumentError(f"grid[{name!r}] contains {value!r}; values must be finite")
    text = f"{name}={value}"
    if not _SAFE.match(text.replace("=", "")):
        raise ArgumentError(f"grid[{name!r}] value {value!r} gives the file name {text!r}; use letters, digits, _.+-")
    return text


def _refuse_aliases(name: str, values: Sequence) -> None:
    """Two values of one argument must differ both as values and as file names (1, 1.0, '1' do not)."""
    seen: dict[str, object] = {}
    for value in values:
        part = _path_part(name, value)
        # named alike (1 and '1'), or equal under another name (1 and 1.0); None is no grid value
        twin = seen.get(part, next((v for v in seen.values() if _same(v, value)), None))
        if twin is not None:
            raise ArgumentError(
                f"grid[{name!r}] holds {twin!r} and {value!r}, which would be one task twice "
                f"(equal values, or both named {part!r}); give each value once, of one type"
            )
        seen[part] = value


def _same(a, b) -> bool:
    """Equal as arguments: ``1 == 1.0`` (but a str equals only the same str)."""
    return (isinstance(a, str) == isinstance(b, str)) and a == b


def grid_tasks(
    out_dir: str,
    worker: str,
    grid: dict[str, Sequence],
    *,
    fixed: dict | None = None,
    cost: Callable[[dict], float] | None = None,
) -> list[Task]:
    """One task per combination of ``grid``'s values.

    Args:
        out_dir: Folder of the result files: ``<out_dir>/<name>=<value>/…/<name>=<value>.json``
            in ``grid``'s key order.
        worker: ``"module:function"``, importable on the workers; it is called with one value
            per grid key plus ``fixed``, and returns a JSON-serializable dict.
        grid: Argument name → the values to try (str, int or float).
        fixed: Arguments every task gets.
        cost: Relative cost of a combination's arguments (longest first); default all equal.

    Returns:
        The tasks, in ``itertools.product`` order of ``grid``.

    Raises:
        ArgumentError: An empty grid or value list, a name in both ``grid`` and ``fixed``, a
            value that cannot name a file, or two values of one argument that are one task twice
            (equal, like ``1`` and ``1.0``, or named alike, like ``1`` and ``'1'``).
    """
    if not isinstance(grid, Mapping):
        raise ArgumentError(f"grid must be a dict of argument name -> values; got {type(grid).__name__}")
    if not grid:
        raise ArgumentError("grid must name at least one argument")
    fixed = dict(fixed or {})
    grid = {name: _grid_values(name, values) for name, values in grid.items()}
    for name, values in grid.items():
        if len(values) == 0:
            raise ArgumentError(f"grid[{name!r}] is empty; give at least one value")
        if name in fixed:
            raise ArgumentError(f"argument {name!r} is both in grid and in fixed")
        _refuse_aliases(name, values)
    tasks = []
    for combination in itertools.product(*grid.values()):
        arguments = dict(zip(grid, combination, strict=True))
        parts = [_path_part(name, value) for name, value in arguments.items()]
        path = os.path.join(out_dir, *parts[:-1], parts[-1] + ".json")
        arguments.update(fixed)
        tasks.append(Task(path, worker, arguments, 1.0 if cost is None else float(cost(arguments))))
    return tasks


def _grid_values(name: str, values) -> tuple:
    """One grid entry's values as a tuple: a list, tuple, range or 1-D NumPy array, not a one-pass iterator."""
    if hasattr(values, "tolist") and getattr(values, "ndim", 1) == 1:  # NumPy array (or a 1-D tensor)
        values = values.tolist()
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ArgumentError(
            f"grid[{name!r}] must be a list or tuple of values; got {type(values).__name__} "
            "(a generator or iterator would be used up by the first pass)"
        )
    return tuple(values)


def sweep_rows(tasks: list[Task], grid: dict[str, Sequence]) -> list[dict]:
    """The finished combinations as rows: the grid's values, then the worker's result.

    Args:
        tasks: From [`grid_tasks`][].
        grid: The same grid (its keys become the first columns).

    Returns:
        One dict per finished task, in task order (unfinished ones are left out).
    """
    results = read_results([task.path for task in tasks])
    finished = [task for task in tasks if task.path in results]
    return [{**{name: task.arguments[name] for name in grid}, **results[task.path]} for task in finished]
