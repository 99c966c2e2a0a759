"""Where a MAP-B-G fit spends its time: a cProfile of ``fit_map`` grouped into phases and kinds of work.

    python benchmarks/profile_fit.py --size 24 --block 2            # 24² / d = 144, region cache
    python benchmarks/profile_fit.py --size 24 --mode cold          # the same fit, cold policy iteration
    python benchmarks/profile_fit.py --size 316 --max-steps 40      # 10⁵ states, first 40 steps
    python benchmarks/profile_fit.py --size 24 --json out.json      # also write the numbers
    python benchmarks/profile_fit.py --compare a.json b.json        # records side by side

The problem is the one of ``scale.py`` (gridworld, ``--block``² features per block, training set
0, β = 100, the Gaussian box prior, one thread), fitted by ``fit_map`` after a warm-up fit, so
lazy imports (torch._dynamo on the first optimizer) are not charged to it.

Two tables, both shares of the profiled fit:

* **phases** (inclusive time of the functions that make each phase, so a phase contains the
  kinds of work below it): region tests of the cache, presweeps, policy iteration (of which
  factorizations), the backward pass (with the adjoint solve), the rest of the log posterior,
  the solve's bookkeeping, and what is left (L-BFGS, line search, projection, the fit loop);
* **kinds of work** (exclusive time of every profiled function, each counted once): SuperLU's
  numeric factorization, its triangular solves, torch kernels (tensor methods and ``torch.*``
  builtins), the autograd engine, NumPy/SciPy, and Python code (ours, torch's, the rest).
  cProfile does not see operator slots, so a kernel reached through ``@``, ``+`` or indexing
  (the sparse mat-vecs of the presweeps, for one) counts as the Python code that applies it.

cProfile adds a per-call cost that weighs most on the small, call-heavy cells, so its total is
above the unprofiled time printed first; compare the shares, not the seconds, with other runs.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)

BETA = 100.0
# Phase -> (file suffix, function name) of the function whose inclusive time it is.
PHASES = {
    "region tests (cache scan)": ("torch_mapirl/solve.py", "_scan_regions"),
    "presweeps (Bellman sweeps)": ("torch_mapirl/mdp/presweep.py", "presweep_policy"),
    "policy iteration": ("torch_mapirl/mdp/policy_iteration.py", "policy_iteration"),
    " of which factorizations": ("torch_mapirl/mdp/systems.py", "factorize_policy"),
    "backward pass (autograd, the adjoint solve)": ("torch/_tensor.py", "backward"),
}
# The phases that make up the solve (the rest of it is bookkeeping).
SOLVE_PARTS = ("region tests (cache scan)", "presweeps (Bellman sweeps)", "policy iteration")


def _kind(path: str, name: str) -> str:
    """The kind of work of one profiled function (by where its code lives)."""
    if name == "<built-in method scipy.sparse.linalg._dsolve._superlu.gstrf>":
        return "SuperLU factorization (gstrf)"
    if name == "<method 'solve' of 'SuperLU' objects>":
        return "SuperLU triangular solves"
    if name == "<method 'run_backward' of 'torch._C._EngineBase' objects>":
        return "autograd engine (C++)"
    if path == "~" and ("torch._C" in name or "built-in method torch." in name or "TensorBase" in name):
        return "torch kernels (C++)"
    if "torch_mapirl" in path:  # with the tensor operators it applies (@, +, indexing): cProfile sees no slots
        return "Python: torch_mapirl, with its tensor operators"
    if "/torch/optim/" in path:
        return "Python: torch.optim"
    if "/torch/" in path:
        return "Python: torch (nn, autograd)"
    if "/numpy/" in path or "/scipy/" in path or "numpy" in name or "scipy" in name:
        return "NumPy / SciPy"
    return "Python: other (builtins, stdlib)"


def _inclusive(stats: dict, suffix: str, name: str) -> float:
    """Inclusive seconds of the functions ``name`` defined in files ending in ``suffix``."""
    return sum(
        ct for (path, _, function), (_, _, _, ct, _) in stats.items() if function == name and path.endswith(suffix)
    )


def profile(size: int, block: int, mode: str, max_steps: int) -> dict:
    """Fit once unprofiled, then once under cProfile; returns both times and the grouped profile."""
    import torch

    from mapirl_paper import build_posterior, make_problem
    from mapirl_paper.timing import warm_up
    from torch_mapirl import fit_map

    torch.set_num_threads(1)
    warm_up()

    def fit(profiler: cProfile.Profile | None = None):
        # a fresh problem each time: build_posterior draws the start from the problem's
        # generator, so a second posterior of the same problem would start elsewhere
        problem = make_problem("gridworld", size=size, block=block, seed=0)
        posterior = build_posterior(problem, "boltzmann", "gaussian", beta=BETA, cache=mode)
        if profiler is not None:
            profiler.enable()
        start = time.perf_counter()
        result = fit_map(posterior, max_steps=max_steps)
        seconds = time.perf_counter() - start
        if profiler is not None:
            profiler.disable()
        return seconds, result, problem

    seconds, result, problem = fit()
    profiler = cProfile.Profile()
    _, profiled, _ = fit(profiler)
    if (profiled.steps, profiled.solver.misses, profiled.solver.hits) != (
        result.steps,
        result.solver.misses,
        result.solver.hits,
    ):
        raise RuntimeError("the profiled fit took another path than the timed one; its shares would not match")
    stats = pstats.Stats(profiler).stats
    total = _inclusive(stats, "torch_mapirl/map.py", "fit_map")
    phases = {label: _inclusive(stats, suffix, name) for label, (suffix, name) in PHASES.items()}
    solve = _inclusive(stats, "torch_mapirl/solve.py", "_solve_all")
    phases["solve bookkeeping (centring, checks, cache)"] = solve - sum(phases[label] for label in SOLVE_PARTS)
    phases["log posterior outside the solve (likelihood, prior)"] = (
        _inclusive(stats, "torch_mapirl/posterior.py", "forward") - solve
    )
    # what is left: L-BFGS and its line search, the projection, the fit loop and its records
    phases["optimizer and fit loop (the rest)"] = total - sum(
        seconds for label, seconds in phases.items() if not label.startswith(" ")
    )
    kinds: dict[str, float] = {}
    for (path, _, name), (_, _, tt, _, _) in stats.items():
        kind = _kind(path, name)
        kinds[kind] = kinds.get(kind, 0.0) + tt
    info = result.solver
    return {
        "size": size,
        "features": problem.mdp.num_features,
        "mode": mode,
        "seconds": seconds,
        "profiled_total": total,
        "steps": result.steps,
        "evaluations": info.hits + info.misses,
        "factorizations": info.factorizations,
        "hits": info.hits,
        "tests": info.tests,
        "sweeps": info.sweeps,
        "phases": phases,
        "kinds": dict(sorted(kinds.items(), key=lambda item: -item[1])),
    }


def _print(record: dict) -> None:
    total = record["profiled_total"]
    evaluations = max(record["evaluations"], 1)
    print(
        f"{record['size']}² grid, mode {record['mode']}: {record['seconds']:.2f} s unprofiled, "
        f"{record['steps']} steps, {record['evaluations']} evaluations, {record['hits']} hits, "
        f"{record['factorizations']} factorizations, {record['tests']} region tests, {record['sweeps']} sweeps"
    )
    print(f"profiled fit: {total:.2f} s ({1e3 * total / evaluations:.2f} ms per evaluation)\n")
    for title, table in (("phase (inclusive)", record["phases"]), ("kind of work (exclusive)", record["kinds"])):
        print(f"| {title} | seconds | share | ms per evaluation |\n|---|---|---|---|")
        for label, seconds in table.items():
            print(f"| {label} | {seconds:.3f} | {100 * seconds / total:.1f}% | {1e3 * seconds / evaluations:.3f} |")
        print()


def _compare(paths: list[str]) -> None:
    """One table of milliseconds per evaluation by phase and kind of work, a column per record."""
    records = []
    for path in paths:
        with open(path) as handle:
            records.append(json.load(handle))
    heads = [f"{r['size']}² d={r['features']} {r['mode']}" for r in records]
    print("| per evaluation (ms; the first three rows: totals) | " + " | ".join(heads) + " |")
    print("|---" * (len(records) + 1) + "|")
    for label, key in (
        ("unprofiled fit (s)", "seconds"),
        ("evaluations", "evaluations"),
        ("factorizations", "factorizations"),
    ):
        print(f"| {label} | " + " | ".join(f"{r[key]:.4g}" for r in records) + " |")
    for table in ("phases", "kinds"):
        labels = list(dict.fromkeys(label for r in records for label in r[table]))
        for label in labels:
            cells = [1e3 * r[table].get(label, 0.0) / max(r["evaluations"], 1) for r in records]
            print(f"| {label.strip()} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
        print("|" + " |" * (len(records) + 1))


def main(argv=None) -> dict:
    """Parse arguments, profile one fit and print (and optionally write) the tables."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=24, help="grid side N (N² states)")
    parser.add_argument("--block", type=int, default=4, help="feature block side (d = (N/block)²)")
    parser.add_argument("--mode", choices=("cached", "warm", "cold"), default="cached")
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument("--json", help="also write the record to this file")
    parser.add_argument(
        "--compare", nargs="+", metavar="JSON", help="only print records written by --json side by side"
    )
    args = parser.parse_args(argv)
    if args.compare:
        _compare(args.compare)
        return {}
    record = profile(args.size, args.block, args.mode, args.max_steps)
    _print(record)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(record, handle, indent=1)
    return record


if __name__ == "__main__":
    main()
