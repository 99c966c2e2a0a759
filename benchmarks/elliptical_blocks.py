"""Effective draws per log-density evaluation of elliptical slice sampling, by the number of blocks (issue 22).

One ellipse through all ``d`` coordinates (``blocks=1``) must clear every wall of a sharp
likelihood at once; ``k`` blocks per iteration meet only the walls of their own coordinates, at
``k`` slice updates per iteration. This measures which ``k`` buys the most: for each env × β of
``benchmarks/toy_text_posterior.py`` (the same posteriors) and each ``--blocks`` count, 2 chains
get about ``--budget`` log-density evaluations each, and the row records bulk ESS (min and
median over coordinates) per 1000 evaluations, R-hat and the wall time (a block move changes
fewer rewards, so policy iteration's warm start needs fewer steps: an evaluation costs less). The chains are short, so
an ESS is a rate to compare between rows, not a converged result; R-hat says how far from one.

Rows go to ``--out`` (JSON), written after each one; a rerun skips the rows it holds.

    python benchmarks/elliptical_blocks.py --envs FrozenLake-v1 --betas 10 --blocks 1 4 8 16 64
    python benchmarks/elliptical_blocks.py --table
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from pathlib import Path

import torch

import torch_mapirl as mi

# evaluations a slice update takes on these posteriors, to size a row's iterations to its budget
_EVALUATIONS_PER_SLICE = 3.0


def _toy_text():
    """The sibling benchmark, imported by its path (its envs and posteriors are the ones measured here)."""
    path = Path(__file__).with_name("toy_text_posterior.py")
    spec = importlib.util.spec_from_file_location("toy_text_posterior", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure(posterior: mi.LogPosterior, blocks: int, budget: int, library_default: bool = False) -> dict:
    """Two in-process chains of about ``budget`` evaluations each; their ESS per 1000 evaluations.

    With ``library_default``, the chains run with ``blocks=None`` (what a user gets), and the
    count the library chose must be ``blocks``.
    """
    iterations = max(40, round(budget / (_EVALUATIONS_PER_SLICE * blocks)))
    warmup = iterations // 4
    samples = mi.sample_posterior(
        posterior,
        iterations,
        warmup_steps=warmup,
        kernel=mi.inference.EllipticalSlice(blocks=None if library_default else blocks),
        num_chains=2,
        generator=0,
        progress=False,
        warn=False,  # a rate on short chains: the row reports R-hat itself
    )
    if samples.extra["blocks"] != blocks:
        raise RuntimeError(
            f"the library's default is {samples.extra['blocks']} blocks, not the {blocks} this row is keyed by"
        )
    per_iteration = samples.extra["evaluations_per_iteration"]
    evaluations = sum(per_iteration) * (warmup + iterations)
    ess = samples.ess()
    return {
        "blocks": blocks,
        "iterations": iterations,
        "evaluations": evaluations,
        "evaluations_per_slice": sum(per_iteration) / len(per_iteration) / blocks,
        "ess_min": float(ess.min()),
        "ess_median": float(ess.quantile(0.5)),
        "ess_min_per_1000": 1000 * float(ess.min()) / evaluations,
        "ess_median_per_1000": 1000 * float(ess.quantile(0.5)) / evaluations,
        "rhat_max": float(samples.rhat().max()),
        "seconds": samples.elapsed,
        "diagnostics": samples.overview()["diagnostics"],
    }


def table(rows: list[dict]) -> str:
    """The rows as markdown, grouped by env and β."""
    lines = [
        "| env | β | d | blocks | evaluations | per slice | ESS min / 1000 | ESS median / 1000 | R-hat max | s "
        "| ESS min / s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in sorted(rows, key=lambda r: (r["env"], r["beta"], r["blocks"])):
        lines.append(
            f"| {row['env']} | {row['beta']:g} | {row['states']} | {row['blocks']} | {row['evaluations']:.0f} | "
            f"{row['evaluations_per_slice']:.1f} | {row['ess_min_per_1000']:.3f} | {row['ess_median_per_1000']:.2f} | "
            f"{row['rhat_max']:.3f} | {row['seconds']:.0f} | {row['ess_min'] / row['seconds']:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    """Measure the rows not yet in ``--out``; returns every row there."""
    toy_text = _toy_text()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(toy_text.ENVS), choices=list(toy_text.ENVS))
    parser.add_argument("--betas", nargs="+", type=float, default=[10.0])
    parser.add_argument("--blocks", nargs="+", default=["1", "auto"], help="counts, or auto (round(√d))")
    parser.add_argument("--budget", type=int, default=20_000, help="log-density evaluations per chain, about")
    parser.add_argument("--out", type=Path, default=Path("results/elliptical_blocks.json"))
    parser.add_argument("--table", action="store_true", help="print --out as a markdown table, and stop")
    args = parser.parse_args(argv)
    rows = json.loads(args.out.read_text()) if args.out.exists() else []
    if args.table:
        print(table(rows))
        return rows
    torch.set_num_threads(1)
    done = {(r["env"], r["beta"], r["blocks"], r["budget"]) for r in rows}
    for env_id in args.envs:
        for beta in args.betas:
            posterior = toy_text.posterior_of(env_id, beta)
            states = posterior.theta().numel()
            for asked in args.blocks:
                # the library's rule for blocks=None, to key the row before it runs (measure checks it)
                blocks = max(1, round(math.sqrt(states))) if asked == "auto" else int(asked)
                if (env_id, beta, blocks, args.budget) in done:
                    continue
                started = time.perf_counter()
                row = {"env": env_id, "beta": beta, "states": states, "budget": args.budget}
                row |= measure(posterior, blocks, args.budget, library_default=asked == "auto")
                rows.append(row)
                done.add((env_id, beta, blocks, args.budget))
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(rows, indent=1))
                print(table([row]).splitlines()[-1], f"({time.perf_counter() - started:.0f} s)", flush=True)
    return rows


if __name__ == "__main__":
    main()
