"""Choosing β by held-out demonstration log-likelihood.

    python examples/choose_beta.py

β (the expert's confidence) is a hyperparameter, not something the MAP can fit: a larger β always
sharpens the likelihood of the training data. Fit the MAP on training trajectories for each β,
then score the learned reward on held-out trajectories with the same likelihood, per
demonstrated step, and keep the β whose rewards predict unseen behaviour best.
"""

from __future__ import annotations

import argparse

import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import int_at_least, positive_float, positive_int


def main(argv=None) -> float:
    """Run the selection; returns the chosen β."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--size", type=positive_int, default=16, help="gridworld side")
    parser.add_argument("--betas", type=positive_float, nargs="+", default=[0.3, 1.0, 3.0, 10.0, 30.0], help="β grid")
    parser.add_argument("--expert-beta", type=positive_float, default=3.0, help="the noisy expert's own Boltzmann β")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of w* and the data")
    args = parser.parse_args(argv)
    generator = torch.Generator().manual_seed(args.seed)
    mdp = envs.gridworld_mdp(args.size, 4)
    truth = mdp.linear_reward(envs.sample_gridworld_weights(mdp.num_features, generator, std=1.0))
    # a noisy (Boltzmann-rational) expert, so that β matters
    expert = torch.softmax(args.expert_beta * mi.policy_iteration(mdp, truth).q, dim=-1)
    train = mi.Demonstrations.sample(mdp, expert, 20, 30, generator)
    held_out = mi.Demonstrations.sample(mdp, expert, 20, 30, generator)
    steps = int(held_out.lengths.sum())
    scores = {}
    for beta in args.betas:
        model = mi.LinearReward(mdp)
        posterior = mi.LogPosterior(model, mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, train, beta=beta))
        mi.fit_map(posterior)
        score = float(mi.BoltzmannLikelihood(mdp, held_out, beta=beta)(model().detach())) / steps
        scores[beta] = score
        print(f"beta {beta:6.2f}: held-out log-likelihood per step {score:8.4f} (higher is better)")
    chosen = max(scores, key=scores.get)
    print(f"chosen beta = {chosen}")
    return chosen


if __name__ == "__main__":
    main()
