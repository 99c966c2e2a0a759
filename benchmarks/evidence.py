"""The evidence by bridge sampling against quadrature: Figure 1's chain and a three-feature gridworld (issue 36).

Every cell draws ``sample_posterior`` (NUTS, the default kernel, 4 chains × (``--warmup`` +
``--draws``)), estimates ``log P(X)`` with ``mi.inference.log_evidence`` and compares it with the
trapezoid rule on grids over the prior's box (``--points`` per axis and 1.5 times as fine),
Richardson-extrapolated in the squared spacing: Q* has kinks, so the rule converges only at second
order (on the gridworld at β = 2 the 41-point rule is off by 0.04, more than three standard errors
of the bridge; 21/41/61/81 points give −239.964, −240.072, −240.094, −240.102, extrapolated
−240.112). The table gives the extrapolation's own error (its distance from the finer rule). It
reports the gap in units of the reported standard error and the seconds of sampling and of the
bridge. Also: the log Bayes factor between two β on the chain, by
both methods. Cells:

* the five-state chain of Figure 1 (β = 1.1; the uniform prior on [0, 1]², and a Gaussian
  N(0.3, 0.4²) truncated to it), 2 parameters;
* a 6×6 gridworld (slip 0.3, γ = 0.9) with its first three 3×3 block features, truncated
  N(0, 0.5²) on [−1, 1]³, 10 × 20 expert demonstrations, β = 2 and 10, 3 parameters.

Results go to ``--out`` (JSON), one entry per cell, written as each finishes; a rerun skips the
finished ones::

    python benchmarks/evidence.py                 # about 5 minutes on this 2-core machine
    python benchmarks/evidence.py --cells chain_uniform --draws 400
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch

import torch_mapirl as mi
from torch_mapirl import envs

HERE = Path(__file__).resolve().parent


def chain_posterior(prior: str, beta: float = 1.1) -> tuple[mi.LogPosterior, float, float]:
    """Figure 1's chain posterior and its box."""
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)
    box = {"uniform": mi.UniformPrior(0.0, 1.0), "gaussian": mi.GaussianPrior(0.3, 0.4, 0.0, 1.0)}[prior]
    return mi.LogPosterior(mi.LinearReward(mdp), box, mi.BoltzmannLikelihood(mdp, demos, beta=beta)), 0.0, 1.0


def gridworld_posterior(beta: float) -> tuple[mi.LogPosterior, float, float]:
    """The three-feature gridworld posterior and its box."""
    generator = torch.Generator().manual_seed(0)
    mdp = envs.gridworld_mdp(6, 3, slip=0.3, discount=0.9)
    features = mdp.features.to_dense()[:, :3]
    weight = torch.tensor([0.8, -0.5, 0.2], dtype=torch.float64)
    expert = mi.policy_iteration(mdp, features @ weight).policy
    demos = mi.Demonstrations.sample(mdp, expert, 10, 20, generator)
    posterior = mi.LogPosterior(
        mi.LinearReward(features), mi.GaussianPrior(0.0, 0.5, -1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=beta)
    )
    return posterior, -1.0, 1.0


CELLS = {
    "chain_uniform": lambda: chain_posterior("uniform"),
    "chain_gaussian": lambda: chain_posterior("gaussian"),
    "chain_uniform_beta3": lambda: chain_posterior("uniform", beta=3.0),
    "gridworld_beta2": lambda: gridworld_posterior(2.0),
    "gridworld_beta10": lambda: gridworld_posterior(10.0),
}


def quadrature(posterior: mi.LogPosterior, low: float, high: float, points: int) -> float:
    """``log ∫ P(X | θ) P(θ) dθ`` over the box by the trapezoid rule on ``points^d`` nodes."""
    d = posterior.theta().numel()
    axis = torch.linspace(low, high, points, dtype=torch.float64)
    nodes = torch.cartesian_prod(*[axis] * d).reshape(-1, d)
    edge = torch.ones(points, dtype=torch.float64)
    edge[0] = edge[-1] = 0.5
    weights = torch.cartesian_prod(*[edge] * d).reshape(-1, d).prod(-1) * ((high - low) / (points - 1)) ** d
    values = []
    with torch.no_grad():
        for chunk in nodes.split(4096):
            rewards = posterior.reward_model.reward_at(chunk.t()).t() if d else None
            values.append(posterior.likelihood(rewards) + posterior.prior(chunk, event_dim=1))
    return float(torch.logsumexp(torch.cat(values) + weights.log(), 0))


def reference(posterior: mi.LogPosterior, low: float, high: float, points: int) -> dict:
    """The trapezoid rule at ``points`` and ``1.5·(points − 1) + 1`` nodes per axis, and its extrapolation."""
    fine_points = 3 * (points - 1) // 2 + 1
    coarse, fine = quadrature(posterior, low, high, points), quadrature(posterior, low, high, fine_points)
    ratio = ((points - 1) / (fine_points - 1)) ** 2  # (h_fine / h_coarse)²
    extrapolated = fine + (fine - coarse) * ratio / (1 - ratio)
    return {
        "quadrature": extrapolated,
        "quadrature_error": abs(extrapolated - fine),
        "quadrature_coarse": coarse,
        "quadrature_fine": fine,
        "quadrature_points": [points, fine_points],
    }


def run_cell(name: str, args) -> dict:
    """Sample and bridge one cell."""
    posterior, low, high = CELLS[name]()
    started = time.perf_counter()
    samples = mi.sample_posterior(
        posterior, args.draws, warmup_steps=args.warmup, num_chains=4, generator=args.seed, progress=False
    )
    sampled = time.perf_counter()
    evidence = mi.inference.log_evidence(posterior, samples, generator=torch.Generator().manual_seed(args.seed))
    bridged = time.perf_counter()
    overview = samples.overview()
    return {
        "cell": name,
        "dimension": posterior.theta().numel(),
        "log_evidence": evidence.log_evidence,
        "standard_error": evidence.standard_error,
        "rhat_max": overview["rhat_max"],
        "ess_bulk_min": overview["ess_min"],
        "effective_draws": evidence.effective_draws,
        "bridge_iterations": evidence.iterations,
        "sampling_seconds": sampled - started,
        "bridge_seconds": bridged - sampled,
        "draws": args.draws,
        "warmup": args.warmup,
    }


def main() -> None:
    """Run the cells not yet in ``--out`` and print the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", nargs="+", choices=list(CELLS), default=list(CELLS))
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--points", type=int, default=201, help="quadrature nodes per axis, 2 parameters")
    parser.add_argument("--points-3d", type=int, default=41, help="quadrature nodes per axis, 3 parameters")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(HERE / "results" / "evidence.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    done = json.loads(out.read_text()) if out.exists() else {}
    for name in args.cells:
        if name not in done:
            done[name] = run_cell(name, args)
        if "quadrature_error" not in done[name]:  # a result of an older version: its bridge kept
            posterior, low, high = CELLS[name]()
            done[name].update(
                reference(posterior, low, high, args.points if done[name]["dimension"] == 2 else args.points_3d)
            )
            done[name]["gap"] = done[name]["log_evidence"] - done[name]["quadrature"]
            done[name]["gap_in_se"] = done[name]["gap"] / done[name]["standard_error"]
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(done, indent=1))
    header = (
        "| cell | d | log Z (bridge) | SE | log Z (quadrature) | quadrature error | gap / SE | R-hat max | ESS min "
        "| s sample | s bridge |"
    )
    print(header)
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.cells:
        r = done[name]
        print(
            f"| {name} | {r['dimension']} | {r['log_evidence']:.4f} | {r['standard_error']:.4f} "
            f"| {r['quadrature']:.4f} | {r['quadrature_error']:.4f} "
            f"| {r['gap_in_se']:+.2f} | {r['rhat_max']:.4f} | {r['ess_bulk_min']:.0f} | {r['sampling_seconds']:.1f} "
            f"| {r['bridge_seconds']:.1f} |"
        )
    if "chain_uniform" in done and "chain_uniform_beta3" in done:
        a, b = done["chain_uniform"], done["chain_uniform_beta3"]
        bridge = a["log_evidence"] - b["log_evidence"]
        error = math.hypot(a["standard_error"], b["standard_error"])
        print(
            f"\nlog Bayes factor β = 1.1 against β = 3 on the chain (uniform prior): bridge {bridge:.4f} ± {error:.4f},"
            " "
            f"quadrature {a['quadrature'] - b['quadrature']:.4f}"
        )


if __name__ == "__main__":
    main()
