"""Your own sweep, β × prior × training set, as a resumable study on this machine or a Ray cluster.

    python examples/ray_sweep.py                                     # 2 worker processes here
    python examples/ray_sweep.py --backend ray                       # a private local Ray
    ray start --head --num-cpus 2                                    # or a cluster ...
    python examples/ray_sweep.py --backend ray --address auto        # ... joined by address

Each combination is one task with its own result file, ``<out>/beta=…/prior=…/seed=….json``;
rerunning the same command skips the finished ones. The worker function must be importable
where the tasks run: here it is this file's ``fit_one`` (the folder is put on the import path
of the workers); in a project, put it in a module your cluster's image installs, or hand Ray a
``runtime_env`` by calling ``ray.init(address, runtime_env=...)`` before ``run_tasks``.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def fit_one(beta: float, prior: str, seed: int, size: int = 8, block: int = 2) -> dict:
    """One MAP-B fit of training set ``seed``: its reward error and value loss (the task's worker)."""
    import torch

    import torch_mapirl as mi
    from torch_mapirl import envs, metrics

    generator = torch.Generator().manual_seed(seed)
    mdp = envs.gridworld_mdp(size, block)
    true_weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    true_reward = mdp.linear_reward(true_weight)
    expert = mi.policy_iteration(mdp, true_reward).policy
    demos = mi.Demonstrations.sample(mdp, expert, 10, 50, generator)
    priors = {
        "gaussian": mi.GaussianPrior(0.0, 0.1, -1.0, 1.0),
        "laplace": mi.LaplacePrior(0.0, 0.1, -1.0, 1.0),
        "uniform": mi.UniformPrior(-1.0, 1.0),
    }
    start = priors[prior].sample((mdp.num_features,), generator)  # Algorithm 1: start at a prior draw
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp, start), priors[prior], mi.BoltzmannLikelihood(mdp, demos, beta=beta)
    )
    result = mi.fit_map(posterior, max_steps=100)
    learned = mdp.linear_reward(result.weight)
    return {
        "reward_error": metrics.reward_error(true_weight, result.weight),
        "value_loss": metrics.value_loss(mdp, true_reward, learned),
        "steps": result.steps,
    }


def main(argv=None) -> list[dict]:
    """Run the sweep; returns its rows (one per combination)."""
    from torch_mapirl.studies import (
        add_study_arguments,
        describe_backend,
        grid_tasks,
        positive_float,
        positive_int,
        run_study,
        sweep_rows,
    )

    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument(
        "--betas", type=positive_float, nargs="+", default=[1.0, 10.0, 100.0], help="Boltzmann β values"
    )
    parser.add_argument(
        "--priors",
        nargs="+",
        choices=("gaussian", "laplace", "uniform"),
        default=["gaussian", "laplace", "uniform"],
        help="priors",
    )
    parser.add_argument("--seeds", type=positive_int, default=3, help="training sets per combination")
    parser.add_argument("--out", default=os.path.join("results", "sweep"), help="result folder")
    add_study_arguments(parser, 2, "worker processes (CPUs of the private local Ray with --backend ray)")
    args = parser.parse_args(argv)
    # worker processes import this file as `ray_sweep`: spawned ones inherit sys.path, and the
    # workers of a private local Ray inherit PYTHONPATH from this process
    sys.path.insert(0, HERE)
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [HERE, os.environ.get("PYTHONPATH")]))
    grid = {"beta": args.betas, "prior": args.priors, "seed": list(range(args.seeds))}
    tasks = grid_tasks(args.out, "ray_sweep:fit_one", grid)
    print(f"sweep: {len(tasks)} fits on {describe_backend(args)}", flush=True)
    run_study(tasks, args)
    rows = sweep_rows(tasks, grid)
    with open(os.path.join(args.out, "sweep.csv"), "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"{'beta':>6} {'prior':9} {'value loss (mean over sets)':>28}")
    for beta in args.betas:
        for prior in args.priors:
            losses = [r["value_loss"] for r in rows if r["beta"] == beta and r["prior"] == prior]
            print(f"{beta:6g} {prior:9} {statistics.fmean(losses):28.4f}")
    return rows


if __name__ == "__main__":
    main()
