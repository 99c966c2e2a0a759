"""What one evaluation of the log posterior costs: SuperLU's own work against everything else.

Every fit step, NUTS leapfrog, Laplace Hessian and PolicyWalk step is one evaluation. This
benchmark times, per call, the sparse LU work (SuperLU's numeric factorizations and triangular
solves, timed at scipy's ``gstrf`` and the SuperLU object it returns) and the rest: our Python, torch's dispatch and
kernels, the autograd engine. Two calls are timed:

* **potential + gradient**: ``θ ↦ (log P(θ | X), ∇ log P)`` as NUTS evaluates it
  (``inference.log_posterior_function`` and one ``torch.autograd.grad``), at points drawn around the
  MAP with the Laplace scale, so that a share of the calls hit the region cache and a share
  solve the MDP;
* **Hessian-vector product**: ``v ↦ ∇² log P · v`` at the MAP (forward over reverse), whose
  arithmetic is two triangular solves with the region's cached factorization.

Problem: the gridworld of Table 2 with one feature per state (ValueWalk's setting at 12²: d = S),
10 × 50 expert demonstrations, ``BoltzmannLikelihood(beta=10)``, ``GaussianPrior(0, 0.1)`` on [−1, 1].
Both calls are timed on both paths, alternating pass after pass in one run (the fastest pass of
each is kept): the generic one (modules, checks and autograd's graph) and the closed-form one (value
and gradient in one pass, one autograd node; the HVP's closed form), which ``fit_map``,
``laplace`` and ``sample_posterior`` use. One thread::

    python benchmarks/overhead.py                         # 144, 576 and 1024 states; HVP at 10^4
    python benchmarks/overhead.py --sizes 12 --calls 200
"""

from __future__ import annotations

import argparse
import time

import torch
from scipy.sparse.linalg._dsolve import _superlu

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.inference import PosteriorEvaluation, log_posterior_function


class SuperLUClock:
    """Times SuperLU's own work: ``gstrf`` (symbolic + numeric factorization) and every ``solve``.

    ``gstrf`` is SuperLU's entry point in scipy, which both ``splu`` and the library's NumPy
    policy loop call (the loop skips ``splu``'s Python checks), so the clock wraps it there.
    """

    def __init__(self) -> None:
        self.seconds, self.factorizations, self.solves = 0.0, 0, 0
        self._gstrf = _superlu.gstrf

    def __enter__(self):
        clock = self

        class Timed:
            def __init__(self, lu) -> None:
                self._lu = lu

            def solve(self, *args, **kwargs):
                started = time.perf_counter()
                try:
                    return self._lu.solve(*args, **kwargs)
                finally:
                    clock.seconds += time.perf_counter() - started
                    clock.solves += 1

            def __getattr__(self, name):
                return getattr(self._lu, name)

        def gstrf(*args, **kwargs):
            started = time.perf_counter()
            try:
                return Timed(self._gstrf(*args, **kwargs))
            finally:
                clock.seconds += time.perf_counter() - started
                clock.factorizations += 1

        _superlu.gstrf = gstrf
        return self

    def __exit__(self, *exc) -> None:
        _superlu.gstrf = self._gstrf

    def reset(self) -> None:
        """Zero the counters."""
        self.seconds, self.factorizations, self.solves = 0.0, 0, 0


def problem(size: int, block: int):
    """The posterior of the module docstring, fitted: ``(posterior, MAP θ, Laplace scale)``."""
    generator = torch.Generator().manual_seed(0)
    mdp = envs.gridworld_mdp(size, block)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    expert = mi.policy_iteration(mdp, mdp.linear_reward(weight)).policy
    demos = mi.Demonstrations.sample(mdp, expert, 10, 50, generator)
    prior = mi.GaussianPrior(0.0, 0.1, -1.0, 1.0)
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp, torch.zeros(mdp.num_features, dtype=torch.float64)),
        prior,
        mi.BoltzmannLikelihood(mdp, demos, beta=10.0),
    )
    result = mi.fit_map(posterior)
    scale = mi.laplace(posterior, result).marginal_std()
    return mdp, posterior, result.weight, scale


def potential_passes(posterior, center, scale, calls: int, clock: SuperLUClock, passes: int) -> dict:
    """Per-call seconds of value + gradient at ``calls`` points ``θ̂ + 0.5·σ ⊙ z``, generic and closed-form.

    The generic path is the modules, their checks and autograd's graph (what a user's own reward
    model takes); the closed-form one is value and gradient in one pass behind one autograd node (what
    ``fit_map`` and NUTS's potential take). The two alternate, pass after pass, each pass from an
    empty region cache warmed on three points; the fastest pass of each is reported, as these
    shared machines drift by ±20% from one pass to the next.
    """
    functions = {"generic": log_posterior_function(posterior), "closed": PosteriorEvaluation(posterior).function()}
    generator = torch.Generator().manual_seed(1)
    points = [
        center + 0.5 * scale * torch.randn(center.shape, generator=generator, dtype=center.dtype) for _ in range(calls)
    ]

    def one_pass(function):
        posterior.likelihood.optimal_q.cache_clear()
        for theta in points[:3]:  # warm the allocator and the first regions
            theta = theta.clone().requires_grad_()
            torch.autograd.grad(function(theta), theta)
        clock.reset()
        started = time.perf_counter()
        for theta in points:
            theta = theta.clone().requires_grad_()
            torch.autograd.grad(function(theta), theta)
        return _row((time.perf_counter() - started) / calls, clock, calls)

    return _fastest(functions, one_pass, passes)


def hvp_passes(posterior, center, calls: int, clock: SuperLUClock, passes: int) -> dict:
    """Per-call seconds of a Hessian-vector product at the MAP, generic and closed-form, alternating.

    Generic: forward-over-reverse through the modules (``torch.func.jvp`` of ``torch.func.grad``).
    Closed form:, one plain and one transposed solve with the region's factors.
    """
    generator = torch.Generator().manual_seed(2)
    directions = [torch.randn(center.shape, generator=generator, dtype=center.dtype) for _ in range(calls)]
    gradient = torch.func.grad(log_posterior_function(posterior))
    product = PosteriorEvaluation(posterior).hessian_vector_product
    functions = {
        "generic": lambda direction: torch.func.jvp(gradient, (center,), (direction,))[1],
        "closed": lambda direction: product(center, direction),
    }

    def one_pass(hvp):
        hvp(directions[0])  # the region is cached from here on
        clock.reset()
        started = time.perf_counter()
        for direction in directions:
            hvp(direction)
        return _row((time.perf_counter() - started) / calls, clock, calls)

    return _fastest(functions, one_pass, passes)


def _fastest(functions: dict, one_pass, passes: int) -> dict:
    best = {}
    for _ in range(passes):
        for path, function in functions.items():
            row = one_pass(function)
            if path not in best or row["ms_per_call"] < best[path]["ms_per_call"]:
                best[path] = row
    return best


def _row(total: float, clock: SuperLUClock, calls: int) -> dict:
    lu = clock.seconds / calls
    return {
        "ms_per_call": 1e3 * total,
        "superlu_ms": 1e3 * lu,
        "other_ms": 1e3 * (total - lu),
        "other_over_superlu": (total - lu) / lu if lu > 0 else float("inf"),
        "factorizations_per_call": clock.factorizations / calls,
        "solves_per_call": clock.solves / calls,
    }


def main(argv=None) -> list[dict]:
    """Print the table; returns its rows."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[12, 24, 32], help="grid sides (S = side²)")
    parser.add_argument("--calls", type=int, default=100, help="timed calls per cell")
    parser.add_argument("--hvp-size", type=int, default=100, help="grid side of the HVP cell (0 skips it)")
    parser.add_argument("--passes", type=int, default=5, help="alternating passes per path (the fastest is kept)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.set_default_dtype(torch.float64)
    header = "| call | S | d | ms/call | SuperLU ms | other ms | other / SuperLU | factorizations | solves |"
    print(header, "|---|---|---|---|---|---|---|---|---|", sep="\n")
    rows = []
    with SuperLUClock() as clock:
        cells = [("potential + gradient", size, 1) for size in args.sizes]
        if args.hvp_size:
            cells.append(("Hessian-vector product", args.hvp_size, 4))
        for call, size, block in cells:
            mdp, posterior, center, scale = problem(size, block)
            if call.startswith("potential"):
                paths = potential_passes(posterior, center, scale, args.calls, clock, args.passes)
            else:
                paths = hvp_passes(posterior, center, max(10, args.calls // 5), clock, args.passes)
            for path, row in paths.items():
                row.update(call=f"{call}, {path}", states=mdp.num_states, d=mdp.num_features)
                rows.append(row)
                print(
                    f"| {row['call']} | {row['states']} | {row['d']} | {row['ms_per_call']:.2f} | "
                    f"{row['superlu_ms']:.2f} | {row['other_ms']:.2f} | {row['other_over_superlu']:.1f}× | "
                    f"{row['factorizations_per_call']:.2f} | {row['solves_per_call']:.2f} |",
                    flush=True,
                )
            speedup = paths["generic"]["ms_per_call"] / paths["closed"]["ms_per_call"]
            print(f"| {call}: closed form {speedup:.2f}× faster than generic | | | | | | | | |", flush=True)
    return rows


if __name__ == "__main__":
    main()
