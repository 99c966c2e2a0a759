"""Why NUTS's step size collapses on a toy-text posterior: its curvature away from the MAP (issue 22).

For CliffWalking-v1, FrozenLake-v1 8×8 (slippery) and Taxi-v4, with one-hot state rewards, a
``GaussianPrior(0, 1)``, 20 expert demonstrations of 100 steps and ``BoltzmannLikelihood(beta)``, it
fits the MAP and its Laplace approximation ``N(θ̂, LLᵀ)``, which is what ``sample_posterior``
whitens with. Then, in the whitened coordinates ``θ = θ̂ + Lz``, it prints:

* the curvature at the MAP: the largest eigenvalue of the precision (the smallest is the prior's 1);
* the curvature at ``--draws`` points ``z ~ N(0, I)``, one Laplace standard deviation out: the
  smallest and largest eigenvalue of the whitened ``−∇² log P`` (exact Hessians through ``Q*``);
* the largest jump of the directional derivative along a whitened line (``z = s·u``,
  ``s ∈ [−3, 3]`` in steps of 0.02): the kinks of ``Q*`` at region faces;
* the leapfrog step that is stable in the stiffest of those regions, ``2/√λ_max``.

    python benchmarks/posterior_geometry.py                 # β ∈ {1, 10, 100}, 16 draws each
    python benchmarks/posterior_geometry.py --envs CliffWalking-v1 --betas 10 --draws 8
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch

import torch_mapirl as mi
from torch_mapirl import envs

ENVS = {"CliffWalking-v1": {}, "FrozenLake-v1": {"map_name": "8x8", "is_slippery": True}, "Taxi-v4": {}}


def problem(env_id: str, beta: float):
    """The posterior of the issue's setting, its MAP fit and the Laplace whitening ``(θ̂, L)``."""
    model = envs.to_tabular_mdp(gym.make(env_id, **ENVS[env_id]))
    mdp = model.mdp
    expert = mi.policy_iteration(mdp, model.reward).policy
    demos = mi.Demonstrations.sample(mdp, expert, 20, 100, torch.Generator().manual_seed(0), terminal=model.terminal)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=beta)
    prior = mi.GaussianPrior(0.0, 1.0)
    posterior = mi.LogPosterior(mi.TabularReward(mdp.num_states), prior, likelihood)
    result = mi.fit_map(posterior)
    laplace = mi.laplace(posterior, result)
    whitening = torch.linalg.cholesky(torch.linalg.inv(laplace.precision))
    visited = int((demos.counts(mdp).sum(1) > 0).sum())

    def log_posterior(theta):
        return likelihood(theta) + prior(theta, enforce_support=False)

    return mdp, visited, result.weight, whitening, laplace.precision, log_posterior


def geometry(env_id: str, beta: float, draws: int, generator: torch.Generator) -> dict:
    """The measures of one posterior (see the module docstring)."""
    mdp, visited, center, whitening, precision, log_posterior = problem(env_id, beta)

    def whitened(z):
        return log_posterior(center + whitening @ z)

    eigenvalues = []
    for _ in range(draws):
        z = torch.randn(mdp.num_states, generator=generator, dtype=torch.float64)
        hessian = torch.func.hessian(whitened)(z)
        eigenvalues.append(torch.linalg.eigvalsh(-hessian))
    direction = torch.randn(mdp.num_states, generator=generator, dtype=torch.float64)
    direction = direction / direction.norm()
    slopes = []
    for s in torch.linspace(-3.0, 3.0, 301, dtype=torch.float64):
        z = (s * direction).requires_grad_()
        slopes.append(float(torch.autograd.grad(whitened(z), z)[0] @ direction))
    jumps = [abs(b - a) for a, b in zip(slopes, slopes[1:], strict=False)]
    tops = sorted(float(e.max()) for e in eigenvalues)
    largest = tops[-1]
    return {
        "env": env_id,
        "beta": beta,
        "states": mdp.num_states,
        "visited": visited,
        "map_max": float(torch.linalg.eigvalsh(precision).max()),
        "draw_min": min(float(e.min()) for e in eigenvalues),
        "draw_max": largest,
        "draw_median_max": tops[len(tops) // 2],
        "jump": max(jumps),
        "stable_step": 2.0 / largest**0.5,
    }


def main(argv=None) -> list[dict]:
    """Print the table; returns its rows."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--betas", nargs="+", type=float, default=[1.0, 10.0, 100.0])
    parser.add_argument("--draws", type=int, default=16, help="points drawn from the Laplace approximation")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    generator = torch.Generator().manual_seed(0)
    columns = ["env", "β", "S (visited)", "λ_max at MAP", "at draws: λ_min / median λ_max / λ_max"]
    columns += ["largest slope jump", "stable step", "s"]
    print("| " + " | ".join(columns) + " |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for env_id in args.envs:
        for beta in args.betas:
            started = time.perf_counter()
            row = geometry(env_id, beta, args.draws, generator)
            rows.append(row)
            print(
                f"| {env_id} | {beta:g} | {row['states']} ({row['visited']}) | {row['map_max']:.3g} | "
                f"{row['draw_min']:.2g} / {row['draw_median_max']:.3g} / {row['draw_max']:.3g} | "
                f"{row['jump']:.3g} | {row['stable_step']:.2g} | "
                f"{time.perf_counter() - started:.0f} |",
                flush=True,
            )
    return rows


if __name__ == "__main__":
    main()
