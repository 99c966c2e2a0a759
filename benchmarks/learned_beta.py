"""The expert's rationality learned: does the joint posterior of (θ, β) cover the β that made the data? (issue 36).

Each run simulates a Boltzmann expert ``π = softmax(β* Q*(Φw*))`` on a 6×6 gridworld (slip 0.3,
γ = 0.9, its four 3×3 block features), samples ``--trajectories`` × 15 steps, and samples the
joint posterior of ``θ = (log β, w)`` with ``mi.ScaledReward(mi.LinearReward(mdp))``, the prior
``log β ~ N(log 3, 1)`` (β log-normal, median 3), ``w ~ N(0, 1)`` and
``BoltzmannLikelihood(beta=1)``, by the default ``sample_posterior`` (NUTS, 4 chains ×
(``--warmup`` + ``--draws``)). Two designs:

* ``calibration``: ``(β*, w*)`` drawn from the prior itself, one draw per seed. When the sampler is
  right, the central credible intervals of β cover β* at their nominal rate over the seeds, and
  the rank of ``log β*`` among the posterior draws is uniform (simulation-based calibration,
  Talts et al. 2018);
* ``tail``: β* fixed at 0.4 or 25 — two prior standard deviations of ``log β`` below and above
  the prior's median — with w* from the prior and 50 trajectories: a mis-specified prior on β,
  to see whether the data pull the posterior to the truth.

Results go to ``--out`` (JSON, one entry per run, written as each finishes; a rerun skips the
finished ones). Runs use ``--workers`` processes of one thread each::

    python benchmarks/learned_beta.py                      # 16 + 6 runs, about 15 minutes here
    python benchmarks/learned_beta.py --seeds 40 --workers 2
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import atomic_write_text

HERE = Path(__file__).resolve().parent
PRIOR_MEDIAN, PRIOR_SPREAD = 3.0, 1.0
TAIL_BETAS = (0.4, 25.0)


def problem(seed: int, beta: float | None, trajectories: int):
    """The gridworld, the expert's (β*, w*) and its demonstrations for one run."""
    generator = torch.Generator().manual_seed(seed)
    mdp = envs.gridworld_mdp(6, 3, slip=0.3, discount=0.9)
    features = mdp.features.to_dense()
    weight = torch.randn(features.shape[1], dtype=torch.float64, generator=generator)
    log_beta = math.log(PRIOR_MEDIAN) + PRIOR_SPREAD * float(torch.randn((), dtype=torch.float64, generator=generator))
    beta = math.exp(log_beta) if beta is None else beta
    q = mi.OptimalQ(mdp)(features @ weight)
    demos = mi.Demonstrations.sample(mdp, torch.softmax(beta * q, -1), trajectories, 15, generator)
    return mdp, features, demos, beta, weight


def run(design: str, seed: int, beta: float | None, args: dict) -> dict:
    """Simulate, sample and score one run."""
    torch.set_num_threads(1)
    trajectories = args["trajectories"] if design == "calibration" else args["tail_trajectories"]
    mdp, features, demos, beta, weight = problem(seed, beta, trajectories)
    d = features.shape[1]
    model = mi.ScaledReward(mi.LinearReward(features))
    prior = mi.GaussianPrior(loc=[math.log(PRIOR_MEDIAN)] + [0.0] * d, scale=[PRIOR_SPREAD] + [1.0] * d)
    posterior = mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.0))
    started = time.perf_counter()
    samples = mi.sample_posterior(
        posterior, args["draws"], warmup_steps=args["warmup"], num_chains=4, generator=seed, progress=False
    )
    seconds = time.perf_counter() - started
    log_beta = samples.samples[..., 0].reshape(-1)
    quantiles = log_beta.quantile(torch.tensor([0.05, 0.25, 0.5, 0.75, 0.95], dtype=log_beta.dtype)).exp()
    overview = samples.overview()
    return {
        "design": design,
        "seed": seed,
        "beta_true": beta,
        "weight_true": weight.tolist(),
        "beta_quantiles_5_25_50_75_95": quantiles.tolist(),
        "covered_50": bool(quantiles[1] <= beta <= quantiles[3]),
        "covered_90": bool(quantiles[0] <= beta <= quantiles[4]),
        "rank": int((log_beta < math.log(beta)).sum()),
        "draws_total": int(log_beta.numel()),
        "rhat_max": overview["rhat_max"],
        "ess_bulk_min": overview["ess_min"],
        "divergences": overview["divergences"],
        "seconds": seconds,
        "seconds_per_effective_sample": seconds / overview["ess_min"],
        "trajectories": trajectories,
    }


def runs(args) -> list[tuple[str, int, float | None]]:
    """Every run of the two designs, keyed by (design, seed, β)."""
    cells = [("calibration", seed, None) for seed in range(args.seeds)]
    cells += [("tail", 100 + seed, beta) for beta in TAIL_BETAS for seed in range(args.tail_seeds)]
    return cells


def report(done: dict) -> None:
    """Coverage, ranks and cost per design."""
    for design in ("calibration", "tail"):
        rows = [r for r in done.values() if r["design"] == design]
        if not rows:
            continue
        n = len(rows)
        c50, c90 = sum(r["covered_50"] for r in rows), sum(r["covered_90"] for r in rows)
        print(f"\n{design}: {n} runs; 50% intervals cover β* in {c50}/{n}, 90% intervals in {c90}/{n}")
        print("| seed | β* | β 5% | 50% | 95% | covered 90% | rank / draws | R-hat max | ESS min | s | s/ESS |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in sorted(rows, key=lambda r: (r["beta_true"], r["seed"])):
            q = r["beta_quantiles_5_25_50_75_95"]
            print(
                f"| {r['seed']} | {r['beta_true']:.3g} | {q[0]:.3g} | {q[2]:.3g} | {q[4]:.3g} | "
                f"{'yes' if r['covered_90'] else 'no'} | {r['rank']}/{r['draws_total']} | {r['rhat_max']:.4f} | "
                f"{r['ess_bulk_min']:.0f} | {r['seconds']:.0f} | {r['seconds_per_effective_sample']:.3f} |"
            )


def main() -> None:
    """Run what is not in ``--out`` yet, then print the tables."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=16, help="calibration runs (truth drawn from the prior)")
    parser.add_argument("--tail-seeds", type=int, default=3, help="runs per tail β")
    parser.add_argument("--trajectories", type=int, default=20)
    parser.add_argument("--tail-trajectories", type=int, default=50)
    parser.add_argument("--draws", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=str(HERE / "results" / "learned_beta.json"))
    args = parser.parse_args()
    out = Path(args.out)
    done = json.loads(out.read_text()) if out.exists() else {}
    settings = vars(args)
    todo = [cell for cell in runs(args) if f"{cell[0]}:{cell[1]}:{cell[2]}" not in done]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run, *cell, settings): cell for cell in todo}
        for future in as_completed(futures):
            design, seed, beta = futures[future]
            done[f"{design}:{seed}:{beta}"] = future.result()
            out.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(out, json.dumps(done, indent=1))
            print(f"finished {design} seed {seed} β* {beta} ({len(done)} of {len(runs(args))})", flush=True)
    report(done)


if __name__ == "__main__":
    main()
