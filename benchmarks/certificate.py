"""Benchmark the stationarity certificate: the default MAP fit with and without it, in one run.

``fit_map`` reports a converged status only at a point its certificate accepts
(:mod:`torch_mapirl.fitting._kinks`), and takes kink steps where the plain rules would stop on a
tie or a kink. This script fits MAP-B-G (β = 100, truncated N(0, 0.1²) prior, default L-BFGS,
region cache) on the five cells of ``map_cache.py``, each training set once with
``certify=False`` (the plain rules) and once with the default, alternating so that both see the
same machine load, and reports steps, kink steps, evaluations, seconds, the log posterior
reached and the reward error. Run::

    python benchmarks/certificate.py             # 3 training sets per cell (~2 minutes)
    python benchmarks/certificate.py --sets 1

Results go to stdout as markdown and to ``benchmarks/results/certificate.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

import torch_mapirl as mi
from mapirl_paper.problems import build_posterior, make_problem
from torch_mapirl.metrics import reward_error

CELLS = [(24, 4), (24, 2), (32, 4), (32, 2), (32, 1)]


def fit_once(size: int, block: int, seed: int, certify: bool) -> dict:
    """One default fit of a training set; its counters, time and outcome."""
    problem = make_problem("gridworld", size=size, block=block, seed=seed)
    posterior = build_posterior(problem, "boltzmann", "gaussian", beta=100.0)
    started = time.perf_counter()
    result = mi.fit_map(posterior, certify=certify)
    seconds = time.perf_counter() - started
    info = result.solver
    return {
        "status": result.status.value,
        "steps": result.steps,
        "kink_steps": result.kink_steps,
        "evaluations": info.hits + info.misses,
        "seconds": seconds,
        "log_posterior": result.log_posterior,
        "reward_error": float(reward_error(problem.true_weight, result.weight)),
        "certified": result.certified,
    }


def main() -> None:
    """Fit every cell's training sets both ways; print the tables and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=3, help="training sets per cell")
    args = parser.parse_args()
    torch.set_num_threads(1)
    fit_once(6, 3, 0, True)  # warm-up: torch.optim's first step imports torch._dynamo
    rows = []
    for size, block in CELLS:
        runs = {False: [], True: []}
        for seed in range(args.sets):
            for certify in (False, True):
                runs[certify].append(fit_once(size, block, seed, certify))
        row = {"grid": f"{size}x{size}", "features": (size // block) ** 2, "runs": {str(k): v for k, v in runs.items()}}
        for certify in (False, True):
            row[str(certify)] = {
                key: sum(run[key] for run in runs[certify]) / args.sets
                for key in ("steps", "kink_steps", "evaluations", "seconds", "log_posterior", "reward_error")
            }
        row["gain"] = [b["log_posterior"] - a["log_posterior"] for a, b in zip(runs[False], runs[True], strict=True)]
        rows.append(row)
    plain = sum(row["False"]["seconds"] for row in rows)
    certified = sum(row["True"]["seconds"] for row in rows)
    print("| grid | d | certify | steps | kink steps | evaluations | seconds | log posterior | ‖w*−w^L‖₂ |")
    print("|" + "---|" * 9)
    for row in rows:
        for certify in ("False", "True"):
            m = row[certify]
            print(
                f"| {row['grid']} | {row['features']} | {certify} | {m['steps']:.1f} | {m['kink_steps']:.1f} "
                f"| {m['evaluations']:.1f} | {m['seconds']:.3f} | {m['log_posterior']:.6f} | {m['reward_error']:.4f} |"
            )
    print()
    for row in rows:
        gains = ", ".join(f"{g:.2e}" for g in row["gain"])
        print(f"{row['grid']} d={row['features']}: log posterior gained per set {gains}")
    print(f"\ntotal seconds: plain {plain:.2f}, certified {certified:.2f}; ratio {certified / plain:.3f}")
    os.makedirs("benchmarks/results", exist_ok=True)
    with open("benchmarks/results/certificate.json", "w") as handle:
        json.dump({"sets": args.sets, "rows": rows, "ratio": certified / plain}, handle, indent=1)


if __name__ == "__main__":
    main()
