"""The main job: one MAP fit with TensorBoard logs and the paper's metrics.

Default: MAP-B-G on the 24×24 gridworld with 36 block features (docs/math.md, The gridworld of Table 2): a fresh true
weight and 10×50 expert demonstrations from ``--seed``, the true truncated Gaussian prior, the
BIRL likelihood, L-BFGS with projection onto the box, and the region cache. Writes
``runs/<experiment>/<env>/<algorithm>/seed<k>/`` (TensorBoard events, config.json, metrics.csv,
summary.json; a taken folder gets ``_2``, ``_3``, …; ``--run-name``, ``--overwrite``) and
prints ‖w*−w^L‖₂, V*−V^L, policy disagreement, cache hit rate and time.

    python scripts/train.py                         # MAP-B-G, 24×24, d = 36
    python scripts/train.py --likelihood maxent --prior uniform --size 32 --block 2
    python scripts/train.py --env chain --beta 1.1 --json
    tensorboard --logdir runs
"""

from __future__ import annotations

import argparse
import json

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from mapirl_paper.paper import TABLE2, TABLE2_COLUMNS
from mapirl_paper.problems import ALGORITHM_LETTERS
from mapirl_paper.train import DEFAULTS, OPTIMIZERS, train
from torch_mapirl.qstar import CACHE_MODES
from torch_mapirl.studies import int_at_least, positive_float, positive_int

#: The paper's MAP-B-G cell of each Table 2 column: (‖w*−w^L‖₂, V*−V^L).
PAPER_MAP_B_G = {
    f"{n}x{n}-d{d}": (TABLE2["reward_error"]["MAP-B-G"][i], TABLE2["value_loss"]["MAP-B-G"][i])
    for i, (n, _, d) in enumerate(TABLE2_COLUMNS)
}


#: Plain words for the fit statuses printed in the first line.
STATUS_WORDS = {
    "converged_rtol": "converged (objective stopped changing; no probe direction rises: certified)",
    "converged_gtol": "converged (gradient vanished; certified)",
    "stalled": "STALLED (no ascent found, gtol not met)",
    "max_steps": "stopped at the step cap",
    "timeout": "stopped at the time limit",
    "no_maximum": "NO MAXIMUM (θ runs off under a flat prior)",
}


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--env", choices=["gridworld", "chain"], default=DEFAULTS["env"], help="the domain")
    p.add_argument("--size", type=positive_int, default=DEFAULTS["size"], help="gridworld side N (N² states)")
    p.add_argument(
        "--block", type=positive_int, default=DEFAULTS["block"], help="feature block side M (d = (N/M)² features)"
    )
    p.add_argument(
        "--likelihood",
        choices=sorted(ALGORITHM_LETTERS["likelihood"]),
        default=DEFAULTS["likelihood"],
        help="boltzmann = BIRL (B), maxent = MaxEnt (E), policy_matching (J), value = MMP's value gap (V), "
        "game = MWAL (G)",
    )
    p.add_argument(
        "--prior",
        choices=sorted(ALGORITHM_LETTERS["prior"]),
        default=DEFAULTS["prior"],
        help="prior over the weights: truncated gaussian (G), uniform box (U), laplace (L)",
    )
    p.add_argument(
        "--beta", type=positive_float, default=DEFAULTS["beta"], help="likelihood confidence β in the expert"
    )
    p.add_argument(
        "--optimizer",
        choices=sorted(OPTIMIZERS),
        default=DEFAULTS["optimizer"],
        help="lbfgs: L-BFGS with strong Wolfe line search, switching to projected gradient at the box",
    )
    p.add_argument(
        "--lr", type=positive_float, default=None, help="learning rate (the optimizer's default when omitted)"
    )
    p.add_argument(
        "--steps",
        type=positive_int,
        default=DEFAULTS["steps"],
        help="step cap (fits stop earlier on convergence, ~30–80 steps)",
    )
    p.add_argument("--seed", type=int_at_least(0), default=DEFAULTS["seed"], help="seed of w* and the demonstrations")
    p.add_argument(
        "--seeds",
        type=positive_int,
        default=1,
        help="run this many training sets (seeds seed..seed+n-1) and report their means",
    )
    p.add_argument("--log-dir", default=DEFAULTS["log_dir"], help="runs root")
    p.add_argument("--experiment", default=DEFAULTS["experiment"], help="experiment name in the runs path")
    p.add_argument(
        "--run-name",
        default=None,
        help="name of this run's folder (<name>-seed<k>); by default seed<k>, or seed<k>_2, _3, … when taken",
    )
    p.add_argument("--overwrite", action="store_true", help="replace the run folder if it exists")
    p.add_argument(
        "--cache",
        choices=CACHE_MODES,
        default=DEFAULTS["cache"],
        help="Q* solve mode: region cache, warm-started or cold policy iteration",
    )
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch intra-op threads; the sparse solves of small MDPs gain nothing from more (README: Threads)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on the last line")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    """Train, print the summary and return it (the mean over training sets with ``--seeds``)."""
    args = parse(argv)
    torch.set_num_threads(args.threads)
    options = {k: v for k, v in vars(args).items() if k not in ("json", "no_progress", "seeds", "threads")}
    options["progress"] = False if args.no_progress else None
    runs = [train(**{**options, "seed": args.seed + k}) for k in range(max(1, args.seeds))]
    summary = runs[0] if len(runs) == 1 else _mean_summary(runs)
    seeds = f"seed {summary['seed']}" if len(runs) == 1 else f"mean of {len(runs)} seeds from {args.seed}"
    print(
        f"{summary['algorithm']} on {summary['env']} ({seeds}): "
        f"{summary['steps']} steps, {STATUS_WORDS.get(summary['status'], summary['status'])}, "
        f"{summary['seconds']:.2f} s"
    )
    key = summary["env"].removeprefix("gridworld")
    paper = PAPER_MAP_B_G.get(key) if summary["algorithm"] == "MAP-B-G" else None

    def beside(index: int) -> str:
        return f"   (paper, mean of 10 sets: {paper[index]})" if paper else ""

    print("  (lower is better for the three errors)")
    print(f"  reward error ||w*-w^L||_2 : {summary['reward_error']:.4f}{beside(0)}")
    print(f"  value loss   V*-V^L       : {summary['value_loss']:.4f}{beside(1)}")
    print(
        f"  policy disagreement       : {summary['policy_disagreement']:.4f}"
        "   (fraction of all states, visited or not, whose optimal actions differ)"
    )
    print(
        f"  cache hit rate            : {summary['cache_hit_rate']:.3f} "
        f"({summary['cache_hits']} hits, {summary['cache_misses']} misses = MDP solves)"
    )
    print(f"  logs                      : {summary['log_dir']}  (tensorboard --logdir {args.log_dir})")
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "weight"}))
    return summary


def _mean_summary(runs: list[dict]) -> dict:
    """Means over several training sets (and the per-seed values under ``runs``)."""
    out = dict(runs[0])
    for key in (
        "reward_error",
        "value_loss",
        "policy_disagreement",
        "log_posterior",
        "steps",
        "cache_hits",
        "cache_misses",
        "cache_hit_rate",
        "solves",
        "seconds",
    ):
        out[key] = sum(r[key] for r in runs) / len(runs)
    out["seconds"] = sum(r["seconds"] for r in runs)
    out["status"] = ",".join(sorted({r["status"] for r in runs}))
    out["seed"] = [r["seed"] for r in runs]
    out["log_dir"] = runs[0]["log_dir"].rsplit("/seed", 1)[0]
    out["runs"] = [{k: r[k] for k in ("seed", "reward_error", "value_loss", "steps", "seconds")} for r in runs]
    return out


if __name__ == "__main__":
    main()
