"""Reproduce Figure 1: the chain posterior, its MAP and its mean, for the Gaussian and uniform priors.

Prints a table beside the paper's claims (the MAP keeps the true policy, a1 everywhere; the
posterior mean does not), saves a PNG of both posteriors with the MAP, the mean and the
optimality-region boundary (needs matplotlib: ``pip install -e ".[plot]"``), and with ``--json``
prints one JSON object on the last line.

    python scripts/reproduce_chain.py                 # β = 1.1 (docs/math.md, The five-state chain of Figure 1)
    python scripts/reproduce_chain.py --beta 1.5 --json
"""

from __future__ import annotations

import argparse
import json
import os

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)

from mapirl_paper.chain import DEFAULT_BETA, chain_figure, plot_chain_figures, region_boundary_slope
from torch_mapirl.studies import int_at_least

SPEC_BOUNDARY = 3.8815


def main(argv=None) -> dict:
    """Reproduce Figure 1 and print it; returns the results."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--beta", type=float, default=DEFAULT_BETA, help="BIRL confidence β")
    parser.add_argument("--points", type=int_at_least(2), default=101, help="grid points per axis (>= 2)")
    parser.add_argument("--out", default=os.path.join("results", "figure1.png"), help="PNG path ('' to skip)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON on the last line")
    args = parser.parse_args(argv)

    slope = region_boundary_slope()
    figures = [chain_figure(prior, beta=args.beta, points=args.points) for prior in ("gaussian", "uniform")]
    print(f"Figure 1, 5-state chain, beta = {args.beta}, {args.points}x{args.points} grid on [0,1]^2")
    print(f"optimality-region boundary of a1-everywhere: r5 = {slope:.4f} r1 (docs/math.md: {SPEC_BOUNDARY})")
    print(
        f"{'prior':9s} {'MAP (fit_map)':>16s} {'MAP (grid)':>14s} {'posterior mean':>16s} "
        f"{'MAP policy':>11s} {'mean policy':>12s}  paper's claim"
    )
    out = {"beta": args.beta, "boundary_slope": slope}

    def fmt(point) -> str:
        return f"({point[0]:.3f}, {point[1]:.3f})"

    def pol(policy) -> str:
        return "".join(f"a{a + 1}"[1] for a in policy)

    for figure in figures:
        map_ok = figure.map_policy == [0] * 5
        mean_ok = figure.mean_policy != [0] * 5
        verdict = (
            "holds"
            if (map_ok and mean_ok)
            else ("differs: " + ("MAP policy is not a1 everywhere" if not map_ok else "the mean keeps the true policy"))
        )
        print(
            f"{figure.prior:9s} {fmt(figure.map_fit):>16s} {fmt(figure.map_grid):>14s} "
            f"{fmt(figure.posterior_mean):>16s} {pol(figure.map_policy):>11s} {pol(figure.mean_policy):>12s}  "
            f"{verdict}"
        )
        out[figure.prior] = {
            "map": figure.map_fit,
            "map_grid": figure.map_grid,
            "posterior_mean": figure.posterior_mean,
            "map_policy": figure.map_policy,
            "mean_policy": figure.mean_policy,
        }
    print("policies list the action per state s1..s5 (1 = a1 move right, 2 = a2 jump to s1).")
    print("Expected at beta = 1.1: Gaussian mean (0.211, 0.685) -> a2 in s1; uniform (0.226, 0.654) -> a2 in s1, s2.")
    if args.out:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            plot_chain_figures(figures, slope, args.out)
            print(f"figure: {args.out}")
        except ImportError:
            print("matplotlib is not installed: no figure (pip install -e '.[plot]')")
    if args.json:
        print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
