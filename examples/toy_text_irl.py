"""IRL on gymnasium's FrozenLake or Taxi: convert the env, demonstrate, fit a MAP reward, compare policies.

    python examples/toy_text_irl.py                      # FrozenLake-v1
    python examples/toy_text_irl.py --env Taxi-v4
    python examples/toy_text_irl.py --env FrozenLake-v1 --map-name 8x8

``to_tabular_mdp`` reads the env's exact model ``P`` (terminal states become absorbing) and, as
the env has no features of its own, gives one indicator feature per state. The expert is the
optimal policy of the env's own reward; its demonstrations end when an episode would
(``terminal=``). A state-action tabular reward with a Gaussian prior and the BIRL likelihood is
fitted by L-BFGS; the learned reward's optimal policy is compared with the expert's on every
state the demonstrations visit (the only states the data say anything about).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.studies import int_at_least, positive_float, positive_int


def main(argv=None) -> float:
    """Run the example; returns the agreement on visited states (1.0 is perfect)."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--env", default="FrozenLake-v1", help="a gymnasium toy-text env id")
    parser.add_argument("--map-name", default=None, choices=("4x4", "8x8"), help="FrozenLake map")
    parser.add_argument("--trajectories", type=positive_int, default=100, help="expert trajectories")
    parser.add_argument("--horizon", type=positive_int, default=100, help="steps per trajectory at most")
    parser.add_argument("--beta", type=positive_float, default=10.0, help="BIRL confidence β in the expert")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of the demonstrations")
    args = parser.parse_args(argv)
    kwargs = {"map_name": args.map_name} if args.map_name else {}
    model = envs.to_tabular_mdp(gym.make(args.env, **kwargs))
    mdp = model.mdp
    expert = mi.policy_iteration(mdp, model.reward).policy
    demos = mi.Demonstrations.sample(mdp, expert, args.trajectories, args.horizon, args.seed, terminal=model.terminal)
    reward_model = mi.TabularReward(mdp.num_states, mdp.num_actions)
    prior = mi.GaussianPrior(0.0, 1.0)
    posterior = mi.LogPosterior(reward_model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=args.beta))
    result = mi.fit_map(posterior)
    learned = mi.policy_iteration(mdp, reward_model().detach()).policy
    visited = demos.visitation(mdp) > 0
    agreement = float((learned == expert)[visited].to(torch.float64).mean())
    print(
        f"{args.env}: {mdp.num_states} states, {mdp.num_actions} actions, {int(demos.lengths.sum())} demonstrated steps"
    )
    print(f"MAP fit: {result.steps} steps, {result.status.value}, log posterior {result.log_posterior:.3f}")
    print(f"learned policy = expert's on {agreement:.1%} of the {int(visited.sum())} visited states (higher is better)")
    return agreement


if __name__ == "__main__":
    main()
