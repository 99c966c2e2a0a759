"""``laplace`` with many features on a small MDP: the low-rank precision against the dense one (issue 38).

The 5×5 gridworld (25 states, 4 actions, slip 0.3, γ = 0.9) with ``d`` dense random features,
a Gaussian prior N(0, 1), 10 × 20 demonstrations of the optimal policy of a random weight and the
Boltzmann likelihood at β = 5. The likelihood's Hessian has rank at most S·A = 100, so the
precision is ``diag(D) + F Fᵀ`` and ``laplace`` keeps it so (``LaplacePosterior.low_rank``);
``--dense`` forces the matrix form for the comparison. Each size runs in its own process, so that
its peak memory (``ru_maxrss``) is its own; the fit is timed apart from ``laplace``::

    python benchmarks/laplace_features.py                       # about 3 minutes here
    python benchmarks/laplace_features.py --sizes 12000 --dense-sizes
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import torch

import torch_mapirl as mi
from torch_mapirl import envs


def measure(d: int, dense: bool) -> dict:
    """Fit, then time ``laplace``, its intervals and 100 draws, in this process."""
    torch.set_num_threads(2)
    generator = torch.Generator().manual_seed(0)
    base = envs.gridworld_mdp(5, 1, slip=0.3, discount=0.9)
    features = torch.rand(25, d, generator=generator, dtype=torch.float64)
    mdp = mi.TabularMDP(base.dense_transitions(), 0.9, features=features)
    weight = torch.randn(d, generator=generator, dtype=torch.float64) / d**0.5
    demos = mi.Demonstrations.sample(mdp, mi.policy_iteration(mdp, features @ weight).policy, 10, 20, generator)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=5.0)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 1.0), likelihood)
    started = time.perf_counter()
    result = mi.fit_map(posterior)
    fitted = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if dense:
        from torch_mapirl.inference import _laplace

        _laplace._low_rank_form = lambda *args: None  # the matrix form, as before the low-rank one
    gaussian = mi.laplace(posterior, result)
    done = time.perf_counter()
    gaussian.credible_interval(0.95)
    gaussian.sample(100, 0)
    used = time.perf_counter()
    return {
        "d": d,
        "form": "low rank" if gaussian.low_rank else "dense",
        "fit_seconds": fitted - started,
        "laplace_seconds": done - fitted,
        "intervals_and_100_draws_seconds": used - done,
        "peak_gb_before_laplace": before / 2**20,
        "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }


def main() -> None:
    """Each size in a fresh process; print a table and the JSON rows."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="*", default=[1000, 3000, 6000, 12000, 24000])
    parser.add_argument("--dense-sizes", type=int, nargs="*", default=[1000, 3000, 6000])
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--dense", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(measure(args.one, args.dense)))
        return
    rows = []
    cells = [(d, False) for d in args.sizes] + [(d, True) for d in args.dense_sizes]
    for d, dense in cells:
        command = [sys.executable, __file__, "--one", str(d)] + (["--dense"] if dense else [])
        out = subprocess.run(command, capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(
            f"| {r['d']} | {r['form']} | {r['fit_seconds']:.2f} | {r['laplace_seconds']:.3f} | "
            f"{r['intervals_and_100_draws_seconds']:.3f} | {r['peak_gb_before_laplace']:.2f} | {r['peak_gb']:.2f} |",
            flush=True,
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
