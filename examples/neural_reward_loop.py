"""A neural reward over features, trained in your own loop with the log posterior as the loss.

    python examples/neural_reward_loop.py

The posterior is an ``nn.Module`` like any other: ``loss = -posterior()`` and a standard
optimizer step. Here a small MLP maps the gridworld's block features to a state reward; a
Gaussian prior on its weights is weight decay. Gradients reach the network through the exact
Q* solve (the region cache answers most steps without solving).
"""

from __future__ import annotations

import argparse

import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import int_at_least, positive_int


class FeatureMLP(torch.nn.Module):
    """``r(s) = MLP(φ(s))`` over fixed features."""

    def __init__(self, features: torch.Tensor, hidden: int = 16) -> None:
        super().__init__()
        self.register_buffer("features", features)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(features.shape[1], hidden, dtype=torch.float64),
            torch.nn.Tanh(),
            torch.nn.Linear(hidden, 1, dtype=torch.float64),
        )

    def forward(self) -> torch.Tensor:
        """The reward of every state, ``(S,)``."""
        return self.net(self.features).squeeze(-1)


def main(argv=None) -> float:
    """Train; returns the value loss V* − V^L of the learned reward (lower is better)."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--size", type=positive_int, default=16, help="gridworld side")
    parser.add_argument("--block", type=positive_int, default=4, help="feature block side (divides --size)")
    parser.add_argument("--steps", type=positive_int, default=200, help="Adam steps")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of w*, the data and the network")
    args = parser.parse_args(argv)
    if args.size % args.block:
        parser.error(f"--block {args.block} must divide --size {args.size} (the features are square blocks)")
    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    mdp = envs.gridworld_mdp(args.size, args.block)
    truth = mdp.linear_reward(envs.sample_gridworld_weights(mdp.num_features, generator))
    demos = mi.Demonstrations.sample(mdp, mi.policy_iteration(mdp, truth).policy, 10, 50, generator)
    model = FeatureMLP(mdp.features.to_dense())
    posterior = mi.LogPosterior(model, mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
    optimizer = torch.optim.Adam(posterior.parameters(), lr=0.01)
    before = mi.metrics.value_loss(mdp, truth, model().detach())
    for step in range(args.steps):
        optimizer.zero_grad()
        loss = -posterior()
        loss.backward()
        optimizer.step()
        if step % 50 == 0:
            print(f"step {step:4d}  -log posterior {float(loss.detach()):10.3f}")
    after = mi.metrics.value_loss(mdp, truth, model().detach())
    info = posterior.likelihood.cache_info()
    print(f"value loss V*-V^L: {before:.4f} before, {after:.4f} after training (lower is better)")
    print(f"region cache: {info.hits} hits, {info.misses} misses (= MDP solves) over {args.steps} steps")
    return after


if __name__ == "__main__":
    main()
