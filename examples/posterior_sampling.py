"""The posterior beyond its mode: NUTS draws, diagnostics, action probabilities, and the Laplace approximation.

    python examples/posterior_sampling.py      # ≈ 30 s with the defaults on a 2-core machine

With the defaults (8×8 gridworld, 2 chains × 100 warm-up + 100 draws) it took 27 s here; the
time grows with ``--size``, ``--warmup`` and ``--draws``. Off a terminal (a log file, CI) each
chain prints a progress line every 10 s with the time it still needs.

``sample_posterior`` runs Pyro's NUTS on the cached adjoint gradient (whitened, unconstrained θ);
``PosteriorSamples`` carries ESS, R-hat and, per state, the posterior probability that each
action is optimal. ``laplace`` approximates the posterior by a Gaussian at the MAP from the exact
Hessian inside the MAP's optimality region.
"""

from __future__ import annotations

import argparse

import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import int_at_least, positive_int


def main(argv=None) -> dict:
    """Sample; returns the summary of the draws."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--size", type=positive_int, default=8, help="gridworld side")
    parser.add_argument("--chains", type=positive_int, default=2, help="NUTS chains")
    parser.add_argument("--warmup", type=positive_int, default=100, help="warm-up iterations per chain")
    parser.add_argument("--draws", type=positive_int, default=100, help="draws per chain after warm-up")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of the data and the chains")
    args = parser.parse_args(argv)
    generator = torch.Generator().manual_seed(args.seed)
    mdp = envs.gridworld_mdp(args.size, 2)
    truth = mdp.linear_reward(envs.sample_gridworld_weights(mdp.num_features, generator))
    demos = mi.Demonstrations.sample(mdp, mi.policy_iteration(mdp, truth).policy, 5, 20, generator)
    prior = mi.GaussianPrior(0.0, 0.1, -1.0, 1.0)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), prior, mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
    samples = mi.sample_posterior(
        posterior,
        args.draws,
        warmup_steps=args.warmup,
        num_chains=args.chains,
        generator=torch.Generator().manual_seed(args.seed),
    )
    summary = samples.overview()
    rhat = summary.get("rhat_max", float("nan"))
    print(f"{args.chains} chains x {args.draws} draws: ESS min {summary['ess_min']:.1f}, R-hat max {rhat:.3f}")
    print(samples.summary_table())  # per coordinate: mean, sd, quantiles, bulk/tail ESS, R-hat
    for problem in samples.problems():  # the same list the SamplerWarning gave, if any
        print(f"  caution: {problem}")
    print(f"posterior mean of w: {samples.mean.numpy().round(3)}")
    print(f"posterior std  of w: {samples.std.numpy().round(3)}")
    probabilities = samples.action_probabilities(mdp)
    print(f"P(action optimal | data) in state 0: {probabilities[0].numpy().round(3)}")
    approximation = mi.laplace(posterior)
    print(f"Laplace std of w:    {approximation.marginal_std().numpy().round(3)}")
    return summary


if __name__ == "__main__":
    main()
