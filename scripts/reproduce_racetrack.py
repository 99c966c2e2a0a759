"""Reproduce Tables 3–4: BIRL vs MAP-B on the 3150-state racetrack, slow and fast experts.

10 training sets × 5 expert episodes (start to goal, capped at 100 steps) per expert; both
methods share the prior N(1, 1) × N(0, 1)⁴ on [−2, 2]⁵ and the Boltzmann likelihood. Writes
``results/racetrack.csv`` / ``results/racetrack.md`` (ours beside the paper's Tables 3–4, with
paired sign-flip tests of "MAP-B stays closer to the fast expert than BIRL") and
``results/racetrack_rollouts.png`` (one rollout of each learned policy on the track). Every fit
is a resumable task under ``results/racetrack/``.

    python scripts/reproduce_racetrack.py --processes 2
    python scripts/reproduce_racetrack.py --quick          # 2 sets, short chains
"""

from __future__ import annotations

import argparse
import os
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from mapirl_paper.problems import make_problem
from mapirl_paper.racetrack import RACETRACK_HYPERPARAMETERS, racetrack_tasks, write_racetrack
from torch_mapirl.envs import load_track, render_track, sample_episodes
from torch_mapirl.metrics import optimal_policy
from torch_mapirl.studies import add_study_arguments, describe_backend, positive_int, read_results, run_study

QUICK = {"seeds": 2, "overrides": {"birl_samples": 100, "map_steps": 60}}


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--seeds", type=positive_int, default=None, help="training sets per expert (10; --quick: 2)")
    p.add_argument(
        "--experts", nargs="+", choices=["slow", "fast"], default=["slow", "fast"], help="Table 3's two expert drivers"
    )
    add_study_arguments(p, max(1, min(2, os.cpu_count() or 1)), "worker processes for the fits")
    p.add_argument(
        "--out", default=None, help="results folder (default results/, results/racetrack-quick/ with --quick)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"small run for tests: {QUICK['seeds']} training sets, PolicyWalk "
        f"{QUICK['overrides']['birl_samples']} samples, MAP {QUICK['overrides']['map_steps']} steps",
    )
    p.add_argument("--no-plot", action="store_true", help="skip the rollout figure (no matplotlib needed)")
    return p.parse_args(argv)


def rollouts(tasks, out: str) -> str:
    """One seeded rollout of the expert's and of each method's set-0 policy, drawn on the track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = read_results([t.path for t in tasks])
    chosen = [r for r in records.values() if r["seed"] == min(x["seed"] for x in records.values())]
    experts = sorted({r["expert"] for r in chosen})
    track = load_track()
    fig, axes = plt.subplots(len(experts), 3, figsize=(12, 4.2 * len(experts)), squeeze=False)
    for row, expert in enumerate(experts):
        problem = make_problem("racetrack", expert=expert, seed=0)
        weights = {"expert": problem.true_weight}
        weights.update(
            {r["method"]: torch.tensor(r["weight"], dtype=torch.float64) for r in chosen if r["expert"] == expert}
        )
        for column, (name, weight) in enumerate(sorted(weights.items(), key=lambda kv: kv[0] != "expert")):
            policy = optimal_policy(problem.mdp, problem.mdp.linear_reward(weight))
            states, _ = sample_episodes(problem.mdp, policy, 1, torch.Generator().manual_seed(7))
            path = [tuple(track.cells[s // 9]) for s in states[0]]
            axes[row][column].imshow(render_track(track, path))
            axes[row][column].set_title(f"{expert} expert: {name} ({len(states[0])} steps)")
            axes[row][column].axis("off")
    fig.tight_layout()
    path = os.path.join(out, "racetrack_rollouts.png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv=None):
    """Run the racetrack study and write its tables; returns ``(rows, tests)`` of :func:`write_racetrack`."""
    args = parse(argv)
    seeds, overrides, out = 10 if args.seeds is None else args.seeds, None, args.out or "results"
    if args.quick:  # an explicit --seeds is kept, not silently replaced by the quick default
        seeds = QUICK["seeds"] if args.seeds is None else args.seeds
        overrides = QUICK["overrides"]
        out = args.out or os.path.join("results", "racetrack-quick")
    tasks = racetrack_tasks(
        os.path.join(out, "racetrack"), experts=args.experts, seeds=range(seeds), overrides=overrides
    )
    print(
        f"racetrack: {len(tasks)} fits ({sum(os.path.exists(t.path) for t in tasks)} already done), "
        f"on {describe_backend(args)}; { ({**RACETRACK_HYPERPARAMETERS, **(overrides or {})}) }",
        flush=True,
    )
    start = time.perf_counter()
    try:
        run_study(tasks, args)
    finally:
        rows, tests = write_racetrack(tasks, out)
    print(f"finished in {time.perf_counter() - start:.0f} s; wrote {os.path.join(out, 'racetrack.csv')} and .md")
    if not args.no_plot:
        try:
            print("rollouts:", rollouts(tasks, out))
        except ImportError:
            print("matplotlib is not installed: no rollout figure (pip install -e '.[plot]')")
    with open(os.path.join(out, "racetrack.md")) as handle:
        print(handle.read())
    return rows, tests


if __name__ == "__main__":
    main()
