"""The posterior on gymnasium's toy-text envs by elliptical slice sampling, and by NUTS where it works (issue 22).

The setting is the one in which NUTS's step size collapsed (docs/results.md): one-hot state
rewards, ``GaussianPrior(0, 1)``, 20 expert demonstrations of 100 steps, ``BoltzmannLikelihood(β)``,
γ = 0.99, on CliffWalking-v1, FrozenLake-v1 8×8 (slippery) and Taxi-v4. Each cell runs
``sample_posterior(kernel=EllipticalSlice(...))`` with 4 chains × ``--draws`` kept draws (``--thinning``
iterations each, after ``--warmup``; each iteration a sweep over ``--blocks`` random blocks of
the coordinates, ``auto`` for the library's default of about √d), and records R-hat, bulk ESS,
evaluations per iteration and the wall time. ``--nuts-only`` runs NUTS instead, 4 chains ×
(``--warmup`` + ``--draws``). With ``--reference``, cells at β = 1 also run NUTS (4 chains ×
500 draws), an independent method that mixes there, and record the largest gap between the
two posterior means in units of the two Monte Carlo standard errors combined; with
``--replicate``, cells at β > 1 run a second elliptical run from other seeds and record the
same gap.

Results go to ``--out`` (JSON, one entry per env × β × thinning × blocks, NUTS alone by its draws), written after each
cell: an interrupted run keeps its finished cells and a rerun skips them.

    python benchmarks/toy_text_posterior.py --processes 2 --reference
    python benchmarks/toy_text_posterior.py --envs CliffWalking-v1 --betas 10 --draws 200 --thinning 2
    python benchmarks/toy_text_posterior.py --envs Taxi-v4 --blocks 1   # one ellipse through all 500
    python benchmarks/toy_text_posterior.py --envs Taxi-v4 --betas 1 --nuts-only   # NUTS, 4 × (1000 + 1000)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import torch

import torch_mapirl as mi
from torch_mapirl import envs

ENVS = {"CliffWalking-v1": {}, "FrozenLake-v1": {"map_name": "8x8", "is_slippery": True}, "Taxi-v4": {}}


def posterior_of(env_id: str, beta: float) -> mi.LogPosterior:
    """The issue's posterior on one env, at its MAP."""
    model = envs.to_tabular_mdp(gym.make(env_id, **ENVS[env_id]))
    mdp = model.mdp
    expert = mi.policy_iteration(mdp, model.reward).policy
    demos = mi.Demonstrations.sample(mdp, expert, 20, 100, generator=0, terminal=model.terminal)
    features = torch.eye(mdp.num_states, dtype=torch.float64)
    posterior = mi.LogPosterior(
        mi.LinearReward(features), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=beta)
    )
    mi.fit_map(posterior)
    return posterior


def diagnostics(samples: mi.PosteriorSamples) -> dict:
    """R-hat, ESS, cost and problems of one run."""
    summary = samples.overview()
    return {
        "rhat_max": summary.get("rhat_max"),
        "ess_min": summary["ess_min"],
        "ess_median": summary["ess_median"],
        "seconds": samples.elapsed,
        "potential_calls": samples.potential_calls,
        "problems": samples.problems(),
        "mean": samples.mean.tolist(),
        "std": samples.std.tolist(),
        "mcse": samples.mcse().tolist(),  # per coordinate: a later run's gap to this one needs its errors
        "diagnostics": summary["diagnostics"],
    }


def mean_gap(first: mi.PosteriorSamples, second: mi.PosteriorSamples) -> float:
    """The largest ``|mean₁ − mean₂| / sqrt(se₁² + se₂²)`` over coordinates (se: the mean's MCSE)."""
    se2 = first.mcse() ** 2 + second.mcse() ** 2
    return float(((first.mean - second.mean).abs() / se2.sqrt()).max())


def run_cell(env_id: str, beta: float, args) -> dict:
    """One env × β: the elliptical run, and NUTS at β = 1 with ``--reference``."""
    posterior = posterior_of(env_id, beta)
    settings = {"num_chains": 4, "processes": args.processes, "progress": "lines", "warn": False, "generator": 0}
    cell = {"env": env_id, "beta": beta, "states": posterior.likelihood.mdp.num_states}
    if args.nuts_only:  # NUTS alone, 4 chains × (--warmup + --draws), where it mixes (thinning 0)
        nuts = mi.sample_posterior(posterior, args.draws, warmup_steps=args.warmup, **settings | {"generator": 1})
        run = diagnostics(nuts) | {"warmup": args.warmup, "draws": args.draws}
        return cell | {"draws": args.draws, "warmup": args.warmup, "thinning": 0, "nuts": run}
    blocks = None if args.blocks == "auto" else args.blocks  # None: the library's default
    elliptical = settings | {"kernel": mi.inference.EllipticalSlice(blocks=blocks, thinning=args.thinning)}
    samples = mi.sample_posterior(posterior, args.draws, warmup_steps=args.warmup, **elliptical)
    cell |= {"draws": args.draws, "warmup": args.warmup, "thinning": args.thinning, "blocks": args.blocks}
    cell["elliptical"] = diagnostics(samples)
    cell["elliptical"]["evaluations_per_iteration"] = samples.extra["evaluations_per_iteration"]
    cell["elliptical"]["blocks_per_iteration"] = samples.extra["blocks"]
    if args.reference and beta == 1.0:
        nuts = mi.sample_posterior(posterior, 500, warmup_steps=500, **settings | {"generator": 1})
        cell["nuts"] = diagnostics(nuts) | {"warmup": 500, "draws": 500}
        cell["mean_gap_in_standard_errors"] = mean_gap(samples, nuts)
    elif args.replicate:
        again = mi.sample_posterior(posterior, args.draws, warmup_steps=args.warmup, **elliptical | {"generator": 1})
        cell["replicate"] = diagnostics(again)
        cell["replicate"]["evaluations_per_iteration"] = again.extra["evaluations_per_iteration"]
        cell["replicate"]["blocks_per_iteration"] = again.extra["blocks"]
        cell["mean_gap_in_standard_errors"] = mean_gap(samples, again)
    return cell


def table(cells: list[dict]) -> str:
    """The cells as a markdown table, one row per run (elliptical, its replicate, NUTS)."""
    columns = ["env", "β", "sampler", "blocks", "chains × (burn-in + draws × thinning)", "R-hat max", "ESS min", "s"]
    columns += ["evaluations per iteration", "gap"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for cell in sorted(cells, key=lambda c: (list(ENVS).index(c["env"]), c["beta"], c["thinning"], str(_key(c)[3]))):
        gap = cell.get("mean_gap_in_standard_errors")
        runs = [("elliptical", cell.get("elliptical")), ("elliptical, other seeds", cell.get("replicate"))]
        runs.append(("NUTS", cell.get("nuts")))
        for name, run in runs:
            if run is None:
                continue
            shape = (
                f"4 × ({run.get('warmup', 500)} + {run.get('draws', 500)})"  # runs before 2026-12-24: 500 + 500
                if name == "NUTS"
                else f"4 × ({cell['warmup']} + {cell['draws']} × {cell['thinning']})"
            )
            per = run.get("evaluations_per_iteration")
            evaluations = "" if per is None else f"{sum(per) / len(per):.1f}"
            # a replicate runs the first run's settings (replicates before 2026-12-24 kept no count)
            first = cell.get("elliptical") or {}
            blocks = "" if name == "NUTS" else run.get("blocks_per_iteration", first.get("blocks_per_iteration", 1))
            lines.append(
                f"| {cell['env']} | {cell['beta']:g} | {name} | {blocks} | {shape} | {run['rhat_max']:.3f} | "
                f"{run['ess_min']:.0f} | {run['seconds']:.0f} | {evaluations} | "
                f"{'' if gap is None or name == 'elliptical' else f'{gap:.1f}'} |"
            )
    return "\n".join(lines)


def _key(cell: dict) -> tuple:
    """What a cell is keyed by: env, β, thinning (0: NUTS alone) and the blocks asked for (NUTS: its draws).

    Cells written before blocks existed ran one ellipse through all coordinates: blocks 1.
    """
    blocks = cell.get("draws", 500) if cell["thinning"] == 0 else cell.get("blocks", 1)
    return cell["env"], cell["beta"], cell["thinning"], blocks


def _blocks(text: str) -> int | str:
    """``--blocks``: a positive count, or ``auto``."""
    return text if text == "auto" else int(text)


def main(argv=None) -> list[dict]:
    """Run the cells not yet in ``--out``; returns every cell there."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--betas", nargs="+", type=float, default=[1.0, 10.0, 100.0])
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--thinning", type=int, default=4)
    parser.add_argument("--blocks", type=_blocks, default="auto", help="random blocks per iteration, or auto (≈ √d)")
    parser.add_argument("--processes", type=int, default=1)
    parser.add_argument("--reference", action="store_true", help="also NUTS at β = 1, and the gap in means")
    parser.add_argument("--nuts-only", action="store_true", help="NUTS alone (recorded with thinning 0)")
    parser.add_argument(
        "--replicate", action="store_true", help="at β > 1, a second elliptical run from other seeds, and the gap"
    )
    parser.add_argument("--out", type=Path, default=Path("results/toy_text_posterior.json"))
    parser.add_argument(
        "--table", nargs="+", type=Path, help="print these result files as one markdown table, and stop"
    )
    args = parser.parse_args(argv)
    if args.table:
        print(table([cell for path in args.table for cell in json.loads(path.read_text())]))
        return []
    torch.set_num_threads(1)
    cells = json.loads(args.out.read_text()) if args.out.exists() else []
    done = {_key(c) for c in cells}
    for env_id in args.envs:
        for beta in args.betas:
            asked = {"env": env_id, "beta": beta, "thinning": 0 if args.nuts_only else args.thinning}
            if _key(asked | {"blocks": args.blocks, "draws": args.draws}) in done:
                continue
            started = time.perf_counter()
            cell = run_cell(env_id, beta, args)
            cells.append(cell)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(cells, indent=1))
            e = cell.get("elliptical") or cell["nuts"]
            print(
                f"{env_id} β={beta:g}: R-hat {e['rhat_max']:.3f}, ESS min {e['ess_min']:.0f}, "
                f"{e['seconds']:.0f} s; cell {time.perf_counter() - started:.0f} s",
                flush=True,
            )
    return cells


if __name__ == "__main__":
    main()
