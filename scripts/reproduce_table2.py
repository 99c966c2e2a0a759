"""Reproduce Table 2: 10 methods × 6 gridworld columns × 10 training sets (docs/math.md, The gridworld of Table 2).

Every fit writes ``results/table2/fits/<method>/<grid>-d<d>/seed<k>.json`` atomically when it
ends and a TensorBoard run under ``runs/table2/``; a killed run resumes without redoing finished
fits. At the end (and after every finished fit) ``results/table2.csv`` and ``results/table2.md``
are rebuilt from the finished fits, ours beside the paper's.

    python scripts/reproduce_table2.py --processes 2         # the whole table
    python scripts/reproduce_table2.py --quick               # 24×24/d=36, 2 sets, short chains
    python scripts/reproduce_table2.py --methods MAP-B-G BIRL-G --columns 24x24-d36
    python scripts/reproduce_table2.py --backend ray --address auto  # on a running Ray cluster
"""

from __future__ import annotations

import argparse
import os
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)

from mapirl_paper.paper import TABLE2_COLUMNS
from mapirl_paper.table2 import HYPERPARAMETERS, METHODS
from mapirl_paper.table2_study import table2_tasks, write_table2
from torch_mapirl.studies import add_study_arguments, describe_backend, positive_int, run_study

COLUMN_NAMES = {f"{n}x{n}-d{d}": (n, m, d) for n, m, d in TABLE2_COLUMNS}
#: --quick: one column, two sets, and a PolicyWalk chain short enough for a test.
QUICK = {
    "columns": ["24x24-d36"],
    "seeds": 2,
    "overrides": {"birl_samples": 500, "map_steps": 100, "mmp_steps": 50, "natpm_steps": 20},
}


def _describe(quick: dict) -> str:
    """The --quick settings in words."""
    shortened = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in quick["overrides"].items())
    return f"column {', '.join(quick['columns'])}, {quick['seeds']} training sets, {shortened}"


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS), help="Table 2 rows to fit")
    p.add_argument(
        "--columns", nargs="+", choices=list(COLUMN_NAMES), default=list(COLUMN_NAMES), help="grid×features columns"
    )
    p.add_argument(
        "--seeds", type=positive_int, default=None, help="training sets per cell, seeds 0..n-1 (10; --quick: 2)"
    )
    add_study_arguments(p, max(1, min(2, os.cpu_count() or 1)), "worker processes for the fits")
    p.add_argument("--out", default=None, help="results folder (default results/, results/table2-quick/ with --quick)")
    p.add_argument("--runs", default="runs", help="TensorBoard runs root")
    p.add_argument("--quick", action="store_true", help=f"small subset for tests: {_describe(QUICK)}")
    p.add_argument(
        "--restarts", type=int, default=1, help="fit_map restarts from prior draws for the MAP methods (best kept)"
    )
    return p.parse_args(argv)


def main(argv=None) -> list[dict]:
    """Run the Table 2 study, write and print its table; returns the table rows."""
    args = parse(argv)
    overrides = None
    columns, seeds = args.columns, 10 if args.seeds is None else args.seeds
    out = args.out or "results"
    if args.quick:  # an explicit --seeds is kept, not silently replaced by the quick default
        columns, overrides = QUICK["columns"], QUICK["overrides"]
        seeds = QUICK["seeds"] if args.seeds is None else args.seeds
        out = args.out or os.path.join("results", "table2-quick")
    if args.restarts != 1:
        overrides = {**(overrides or {}), "map_restarts": args.restarts}
    fits_dir = os.path.join(out, "table2")
    tasks = table2_tasks(
        fits_dir,
        methods=args.methods,
        columns=[COLUMN_NAMES[c] for c in columns],
        seeds=range(seeds),
        runs_root=args.runs,
        overrides=overrides,
    )
    done_before = sum(os.path.exists(t.path) for t in tasks)
    print(
        f"Table 2: {len(tasks)} fits ({done_before} already done) on {describe_backend(args)}; "
        f"hyperparameters {HYPERPARAMETERS if overrides is None else {**HYPERPARAMETERS, **overrides}}",
        flush=True,
    )
    start = time.perf_counter()
    last_write = [start]

    def refresh(_path: str) -> None:
        # rebuild the tables at most every 30 s while the study runs (each rebuild rereads every fit)
        if time.perf_counter() - last_write[0] >= 30:
            write_table2(tasks, out)
            last_write[0] = time.perf_counter()

    try:
        run_study(tasks, args, on_done=refresh)
    finally:
        rows = write_table2(tasks, out)
    print(f"finished in {time.perf_counter() - start:.0f} s; wrote {os.path.join(out, 'table2.csv')} and table2.md")
    _print(rows)
    return rows


def _print(rows: list[dict]) -> None:
    print(f"{'method':9} {'column':14} {'metric':13} {'ours':>16} {'paper':>6}  n")
    for row in rows:
        ours = "not run" if row["mean"] == "" else f"{float(row['mean']):.3f} ± {float(row['std']):.3f}"
        print(
            f"{row['method']:9} {row['grid'] + '-d' + str(row['features']):14} {row['metric']:13} "
            f"{ours:>16} {row['paper'] or 'n.a.':>6}  {row['n']}"
        )


if __name__ == "__main__":
    main()
