"""The main job (interim): solve the default gridworld and report its optimal value.

Draws the true block weights w* ~ N(0, 0.1²) truncated to |w| ≤ 1 from ``--seed`` (SPEC §7.2),
solves the MDP exactly with policy iteration, samples the expert's demonstrations and prints
what a MAP fit will start from. It becomes the MAP-B-G fit once the MAP core lands.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

import torch_mapirl as mi
from torch_mapirl import envs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=24, help="grid side N")
    parser.add_argument("--block", type=int, default=4, help="feature block side M")
    parser.add_argument("--seed", type=int, default=0, help="seed of the true weights and the data")
    parser.add_argument("--trajectories", type=int, default=10)
    parser.add_argument("--horizon", type=int, default=50)
    parser.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    args = parser.parse_args()

    generator = torch.Generator().manual_seed(args.seed)
    mdp = envs.gridworld_mdp(args.size, args.block)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    start = time.perf_counter()
    solution = mi.policy_iteration(mdp, mdp.linear_reward(weight))
    seconds = time.perf_counter() - start
    demos = mi.Demonstrations.sample(mdp, solution.policy, args.trajectories, args.horizon, generator)
    optimal_value = float(mdp.initial @ solution.values)
    visited = int((demos.counts(mdp).sum(1) > 0).sum())
    print(f"gridworld {args.size}x{args.size}, {mdp.num_features} block features, seed {args.seed}")
    print(f"V*(alpha) of the true reward: {optimal_value:.4f} "
          f"(policy iteration: {solution.iterations} steps, {seconds * 1e3:.1f} ms)")
    print(f"expert data: {len(demos)} x {args.horizon} steps, {visited} of {mdp.num_states} states visited")
    print(f"empirical discounted value of the data: {float(demos.occupancy(mdp).sum(1) @ mdp.linear_reward(weight)):.4f}")
    if args.json:
        print(json.dumps({"optimal_value": optimal_value, "iterations": solution.iterations,
                          "seconds": seconds, "visited_states": visited}))


if __name__ == "__main__":
    main()
