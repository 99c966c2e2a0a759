"""The one runner's loop against Pyro's ``MCMC`` on the same potential, seed and kernel (issue 35).

    python benchmarks/kernel_runner.py            # Figure 1's chain and a 12×12 gridworld, 3 repeats

``sample_posterior`` steps Pyro's NUTS kernel with ``run_steps`` instead of Pyro's ``MCMC``. This
times one chain both ways, interleaved (runner, MCMC, runner, ...), on the same whitened
potential from the same seed, checks that the draws are identical, and prints the median
seconds of each and their ratio. One process, one thread.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from mapirl_paper.problems import build_posterior, make_problem
from torch_mapirl import inference


def _pyro_chain(potential, seed: int, warmup: int, draws: int) -> torch.Tensor:
    from pyro.infer.mcmc import MCMC, NUTS

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        z0 = torch.randn(potential.space.dimension, dtype=potential.space.dtype)
        mcmc = MCMC(
            NUTS(potential_fn=potential),
            num_samples=draws,
            warmup_steps=warmup,
            initial_params={"z": z0},
            disable_progbar=True,
        )
        mcmc.run()
    with torch.no_grad():
        return potential.theta_of_u(potential.u_of_z(mcmc.get_samples()["z"].to(potential.space.dtype)))


def measure(name: str, posterior, warmup: int, draws: int, repeats: int) -> dict:
    """Median seconds of one NUTS chain by the runner and by Pyro's MCMC, and whether the draws agree."""
    space = inference.parameter_space(posterior)
    potential = inference.whitened_potential(posterior, space, posterior.theta().detach())
    ours, theirs, same = [], [], True
    for _ in range(repeats):
        started = time.perf_counter()
        with torch.random.fork_rng(devices=[]):  # as sample_posterior runs a chain
            torch.manual_seed(7)
            stepper = inference.NUTS().setup(potential, 7, warmup, warmup + draws)
            draws_here = inference.run_steps(stepper, warmup, draws, 1)
        ours.append(time.perf_counter() - started)
        started = time.perf_counter()
        reference = _pyro_chain(potential, 7, warmup, draws)
        theirs.append(time.perf_counter() - started)
        same &= torch.equal(draws_here, reference)
    row = {"problem": name, "runner_s": statistics.median(ours), "pyro_mcmc_s": statistics.median(theirs)}
    return row | {"ratio": row["runner_s"] / row["pyro_mcmc_s"], "identical_draws": same}


def main(argv=None) -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    problems = [
        ("chain (d = 2)", build_posterior(make_problem("chain"), "boltzmann", "gaussian", beta=1.1), 200, 200),
        (
            "gridworld 12x12, d = 16",
            build_posterior(make_problem("gridworld", size=12, block=3, seed=0), "boltzmann", "gaussian"),
            50,
            50,
        ),
    ]
    print("| problem | runner (s) | Pyro MCMC (s) | runner / MCMC | identical draws |")
    print("|---|---|---|---|---|")
    for name, posterior, warmup, draws in problems:
        row = measure(name, posterior, warmup, draws, args.repeats)
        print(
            f"| {row['problem']} | {row['runner_s']:.2f} | {row['pyro_mcmc_s']:.2f} | {row['ratio']:.3f} | "
            f"{row['identical_draws']} |"
        )


if __name__ == "__main__":
    main()
