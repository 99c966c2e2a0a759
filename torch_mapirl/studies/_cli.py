"""The command-line options every study script shares: where its tasks run and how they are shown.

``--backend {processes,ray}``, ``--address``, ``--processes``, ``--num-cpus``, ``--max-retries``
and ``--no-progress`` mean the same in ``reproduce_table2.py``, ``reproduce_racetrack.py``,
``reproduce_timing.py`` and ``reproduce_posterior.py table2``; [`run_study`][] runs the tasks
with them and turns Ctrl-C into exit status 130 once the runner has said how to resume.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from torch_mapirl.studies._runner import BACKENDS, Task, run_tasks

__all__ = ["add_study_arguments", "describe_backend", "run_study", "positive_int", "positive_float", "int_at_least"]


def positive_int(text: str) -> int:
    """An ``argparse`` type: an int ≥ 1, so that ``--seeds 0`` is an error, not a run that does nothing.

    Args:
        text: The command-line value.

    Returns:
        The int.

    Raises:
        argparse.ArgumentTypeError: ``text`` is not an int ≥ 1 (argparse prints it and exits 2).
    """
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an int >= 1; got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an int >= 1; got {value} (nothing would run)")
    return value


def positive_float(text: str) -> float:
    """An ``argparse`` type: a finite number > 0 (a learning rate, a β), refused before anything is written.

    Like [`positive_int`][], it raises ``argparse.ArgumentTypeError`` otherwise (exit status 2).
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0; got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0; got {value}")
    return value


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An ``argparse`` type: an int ≥ ``minimum`` (e.g. 4 draws, which an ESS needs; 2 grid points).

    Args:
        minimum: The smallest value that gives a meaningful run.

    Returns:
        The type function; it raises ``argparse.ArgumentTypeError`` (exit 2) otherwise.
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an int >= {minimum}; got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an int >= {minimum}; got {value}")
        return value

    parse.__name__ = f"int >= {minimum}"
    return parse


def add_study_arguments(parser: argparse.ArgumentParser, processes: int, processes_help: str) -> None:
    """Add the shared options to ``parser``.

    Args:
        parser: The script's parser.
        processes: Default of ``--processes``.
        processes_help: What ``--processes`` means for this script.
    """
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="processes",
        help="where the fits run: worker processes on this machine, or Ray tasks (pip install torch_mapirl[ray])",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: 'auto' (started by `ray start` on this machine) or ray://host:port; "
        "without it --backend ray starts a private local Ray with --processes CPUs",
    )
    parser.add_argument("--processes", type=int, default=processes, help=processes_help)
    parser.add_argument("--num-cpus", type=int, default=1, help="CPUs (and torch threads) per Ray task")
    parser.add_argument(
        "--max-retries", type=int, default=2, help="further attempts of a fit whose worker fails or dies"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")


def describe_backend(args: argparse.Namespace) -> str:
    """Where the fits run, in words, for the script's first line."""
    if args.backend == "ray":
        where = f"Ray at {args.address}" if args.address else f"a private local Ray with {args.processes} CPUs"
        return f"{where}, {args.num_cpus} CPU per task"
    return f"{args.processes} processes" if args.processes > 1 else "this process"


def run_study(tasks: list[Task], args: argparse.Namespace, on_done: Callable[[str], None] | None = None) -> list[str]:
    """[`run_tasks`][torch_mapirl.studies.run_tasks] with the shared options.

    Raises:
        SystemExit: Status 130 on Ctrl-C, after the in-flight tasks are cancelled; a caller's
            ``finally`` still runs (the scripts rebuild their tables there). Status 1 with the
            ``pip install`` line when the backend's extra (Pebble, Ray) is missing.
    """
    try:
        return run_tasks(
            tasks,
            backend=args.backend,
            processes=args.processes,
            address=args.address,
            num_cpus=args.num_cpus,
            max_retries=args.max_retries,
            progress=False if args.no_progress else None,
            on_done=on_done,
        )
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    except ImportError as error:
        if "pip install" not in str(error):
            raise
        raise SystemExit(f"error: {error}") from None  # a missing extra: its pip line, not a traceback
