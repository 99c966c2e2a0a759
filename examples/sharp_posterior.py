"""A sharp posterior on a user's own MDP: CliffWalking at β = 10, where NUTS crawls and elliptical slices do not.

    python examples/sharp_posterior.py                 # 4 chains × 1000 draws; about 75 s on 2 cores
    python examples/sharp_posterior.py --draws 200 --thinning 1

One-hot state rewards, a ``GaussianPrior(0, 1)`` and 20 expert demonstrations of 100 steps, with
``BoltzmannLikelihood(beta=10)`` at γ = 0.99. NUTS's adapted step size falls to about 1e-5 on this
posterior (R-hat 6 after 20 minutes), because the curvature at the walls where an expert's action
stops winning is 10³–10⁵ times the curvature inside. ``EllipticalSlice`` has no step size: each
iteration sweeps the 48 rewards in about √48 random blocks, and for each block draws an ellipse
through θ from the prior and shrinks an angle bracket until the slice holds. It prints the
diagnostics, the problems the sampler found (none once it has mixed), and the posterior
probability that the expert's action is optimal at the states the data visit.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import positive_float, positive_int


def main(argv=None) -> dict:
    """Sample; returns the summary of the draws."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--beta", type=positive_float, default=10.0, help="Boltzmann inverse temperature")
    parser.add_argument("--chains", type=positive_int, default=4, help="chains")
    parser.add_argument("--warmup", type=positive_int, default=1000, help="burn-in iterations per chain")
    parser.add_argument("--draws", type=positive_int, default=1000, help="draws kept per chain")
    parser.add_argument("--thinning", type=positive_int, default=2, help="iterations per kept draw")
    parser.add_argument(
        "--blocks", type=int, default=None, help="blocks each iteration sweeps (the library's round(√d) if omitted)"
    )
    parser.add_argument("--processes", type=int, default=2, help="worker processes for the chains")
    args = parser.parse_args(argv)
    model = envs.to_tabular_mdp(gym.make("CliffWalking-v1"))
    mdp = model.mdp
    expert = mi.policy_iteration(mdp, model.reward).policy
    demos = mi.Demonstrations.sample(mdp, expert, 20, 100, generator=0, terminal=model.terminal)
    features = torch.eye(mdp.num_states, dtype=torch.float64)  # one reward per state
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=args.beta)
    posterior = mi.LogPosterior(mi.LinearReward(features), mi.GaussianPrior(0.0, 1.0), likelihood)
    mi.fit_map(posterior)
    started = time.perf_counter()
    samples = mi.sample_posterior(
        posterior,
        args.draws,
        warmup_steps=args.warmup,
        num_chains=args.chains,
        kernel=mi.inference.EllipticalSlice(blocks=args.blocks, thinning=args.thinning),
        processes=args.processes,
        generator=0,
    )
    summary, seconds = samples.overview(), time.perf_counter() - started
    print(
        f"{args.chains} chains x {args.draws} draws (thinning {args.thinning}) in {seconds:.0f} s: "
        f"ESS min {summary['ess_min']:.0f}, R-hat max {summary.get('rhat_max', float('nan')):.3f}, "
        f"{samples.potential_calls} likelihood evaluations"
    )
    for problem in samples.problems():
        print(f"  caution: {problem}")
    visited = (demos.counts(mdp).sum(1) > 0).nonzero().flatten()
    optimal = samples.action_probabilities(mdp)[visited, expert[visited]]
    print(f"P(the expert's action is optimal | data) at the {len(visited)} visited states: {optimal.numpy().round(2)}")
    return summary


if __name__ == "__main__":
    main()
