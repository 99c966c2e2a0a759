"""The posterior studies: the chain against quadrature, ValueWalk's setting, Table 2's BIRL rows by NUTS.

Each study writes one JSON per unit of work under ``--out`` (an existing file is finished and
is not redone), so an interrupted run loses nothing finished::

    python scripts/reproduce_posterior.py chain
    python scripts/reproduce_posterior.py valuewalk
    python scripts/reproduce_posterior.py table2 --processes 2                 # all 6 columns × 2 priors × 10 sets
    python scripts/reproduce_posterior.py table2 --columns 24:4 --seeds 0 1 2   # a subset
    python scripts/reproduce_posterior.py table2 --priors uniform --columns 24:4 --seeds 0 1 2   # BIRL-U at β = 100
                                         # (elliptical slices, one block per coordinate, unless --kernel is given)
    python scripts/reproduce_posterior.py figure                               # needs a 24×24 / d = 36 table2 fit
"""

from __future__ import annotations

import argparse
import json
import os

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from mapirl_paper.cli import table2_column
from mapirl_paper.posterior import chain_study, valuewalk_study
from mapirl_paper.posterior_table import figure_gridworld, posterior_tasks, write_posterior_table
from torch_mapirl.studies import (
    add_study_arguments,
    atomic_write_text,
    describe_backend,
    int_at_least,
    positive_int,
    run_study,
)


def _write_json(path: str, payload: dict) -> None:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    atomic_write_text(path, json.dumps(payload, indent=1, sort_keys=True) + "\n")


def _show(path: str) -> None:
    with open(path) as handle:
        print(handle.read())


class _Formatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default."""


def main(argv=None) -> None:
    """Parse the command line and run one study."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=_Formatter)
    parser.add_argument("study", choices=("chain", "valuewalk", "table2", "figure"), help="which study to run")
    parser.add_argument("--out", default="results/posterior", help="result folder")
    add_study_arguments(parser, 1, "worker processes for table2")
    parser.add_argument(
        "--columns", nargs="+", type=table2_column, default=None, help="table2 columns as N:M (all six when omitted)"
    )
    parser.add_argument(
        "--priors", nargs="+", choices=("gaussian", "uniform"), default=["gaussian", "uniform"], help="table2 priors"
    )
    parser.add_argument(
        "--seeds", nargs="+", type=int_at_least(0), default=list(range(10)), help="table2 training sets"
    )
    parser.add_argument("--chains", type=positive_int, default=None, help="table2 NUTS chains (4 when omitted)")
    parser.add_argument(
        "--warmup",
        type=int_at_least(0),
        default=None,
        help="table2 warm-up per chain (150 when omitted; 200 for BIRL-U's default sampler)",
    )
    parser.add_argument(
        "--draws",
        type=int_at_least(4),
        default=None,
        help="table2 draws per chain, >= 4 (150 when omitted; 400 for BIRL-U's default)",
    )
    parser.add_argument(
        "--kernel",
        choices=("nuts", "elliptical"),
        default=None,
        help="table2 sampler; when omitted, NUTS for BIRL-G, and for BIRL-U elliptical slices with one block per "
        "coordinate, 4 chains x (200 + 400 x 4) unless --warmup/--draws/--thinning/--blocks say otherwise",
    )
    parser.add_argument("--thinning", type=positive_int, default=None, help="table2 iterations per kept draw")
    parser.add_argument(
        "--blocks",
        type=positive_int,
        default=None,
        help="table2 elliptical blocks per iteration (d for BIRL-U's default, else about √d, if omitted)",
    )
    parser.add_argument("--walk-steps", type=positive_int, default=100_000, help="PolicyWalk steps (valuewalk)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.study == "chain":
        path = os.path.join(args.out, "chain.json")
        if not os.path.exists(path):
            _write_json(path, chain_study(draws_dir=args.out))
        _show(path)
    elif args.study == "valuewalk":
        path = os.path.join(args.out, "valuewalk.json")
        if not os.path.exists(path):
            _write_json(path, valuewalk_study(args.out, walk_steps=args.walk_steps))
        _show(path)
    elif args.study == "table2":
        columns = args.columns
        settings = {
            key: value
            for key, value in (
                ("num_chains", args.chains),
                ("warmup_steps", args.warmup),
                ("num_samples", args.draws),
                ("kernel", args.kernel),
                ("thinning", args.thinning),
                ("blocks", args.blocks),
            )
            if value is not None
        }
        tasks = posterior_tasks(args.out, columns=columns, priors=args.priors, seeds=args.seeds, settings=settings)
        print(f"BIRL posterior: {len(tasks)} fits to run on {describe_backend(args)}", flush=True)
        run_study(tasks, args)
        print(write_posterior_table(args.out))
    else:
        print(figure_gridworld(args.out))


if __name__ == "__main__":
    main()
