"""Benchmark the optimality-region cache: MAP-B-G to convergence in cold, warm and cached modes.

* cold   — every evaluation solves the MDP by policy iteration from scratch (the paper's baseline);
* warm   — policy iteration warm-started from the previous evaluation's policy, no region cache;
* cached — Algorithm 1's region cache (OptimalQ's default).

All three give identical objective values and gradients (tested in tests/qstar/test_solve.py), so
each configuration takes the same optimizer path; only the time differs. Reports steps,
evaluations, MDP solves, factorizations, cache hits, seconds to convergence and the final
metrics, on the paper's 24×24 (d = 36, 144) and 32×32 (d = 64, 256, 1024) gridworlds, averaged
over training sets (the MaxEnt timing is ``maxent_vs_imitation.py``). Run::

    python benchmarks/map_cache.py              # 3 training sets per cell (~3 minutes)
    python benchmarks/map_cache.py --sets 1 --quick

Results go to stdout as markdown and to ``benchmarks/results/map_cache.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from mapirl_paper.timing import CACHE_MODES_TIMED as MODES
from mapirl_paper.timing import cache_timing, warm_up

CELLS = [(24, 4), (24, 2), (32, 4), (32, 2), (32, 1)]


def run_cell(size: int, block: int, sets: int, beta: float) -> dict:
    """Mean per-set counters and seconds of each mode over ``sets`` training sets."""
    out = {"grid": f"{size}x{size}", "features": (size // block) ** 2}
    runs = [cache_timing(size, block, seed, beta=beta, max_steps=500) for seed in range(sets)]
    for mode in MODES:
        out[mode] = {k: sum(run[mode][k] for run in runs) / sets for k in runs[0][mode]}
    out["speedup_vs_cold"] = out["cold"]["seconds"] / out["cached"]["seconds"]
    out["speedup_vs_warm"] = out["warm"]["seconds"] / out["cached"]["seconds"]
    return out


def markdown(rows: list[dict]) -> str:
    """The results as two Markdown tables: per-mode counts and the cache speed-ups."""
    lines = [
        "| grid | d | mode | steps | evaluations | MDP solves | factorizations | hits | seconds | ‖w*−w^L‖₂ | V*−V^L |",
        "|" + "---|" * 11,
    ]
    for row in rows:
        for mode in MODES:
            m = row[mode]
            lines.append(
                f"| {row['grid']} | {row['features']} | {mode} | {m['steps']:.1f} | {m['evaluations']:.1f} "
                f"| {m['solves']:.1f} | {m['factorizations']:.1f} | {m['hits']:.1f} | {m['seconds']:.3f} "
                f"| {m['reward_error']:.3f} | {m['value_loss']:.3f} |"
            )
    lines.append("")
    lines.append("| grid | d | cached vs cold | cached vs warm |")
    lines.append("|---|---|---|---|")
    for row in rows:
        lines.append(
            f"| {row['grid']} | {row['features']} | {row['speedup_vs_cold']:.2f}× | {row['speedup_vs_warm']:.2f}× |"
        )
    return "\n".join(lines)


def main() -> None:
    """Run the benchmark, print the tables and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=3, help="training sets (seeds) per cell")
    parser.add_argument("--beta", type=float, default=100.0)
    parser.add_argument("--quick", action="store_true", help="only 24×24 with d = 36")
    parser.add_argument("--out", default=None, help="JSON path (default: results/map_cache[-quick].json)")
    args = parser.parse_args()
    # a quick run never overwrites the recorded full results
    args.out = args.out or os.path.join(
        os.path.dirname(__file__), "results", "map_cache-quick.json" if args.quick else "map_cache.json"
    )
    torch.set_num_threads(1)
    cells = CELLS[:1] if args.quick else CELLS
    warm_up()
    rows = []
    for size, block in cells:
        rows.append(run_cell(size, block, args.sets, args.beta))
        print(f"done {size}x{size} d={(size // block) ** 2}", flush=True)
    print(markdown(rows))
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    meta = {
        "torch": torch.__version__,
        "python": platform.python_version(),
        "threads": 1,
        "sets": args.sets,
        "beta": args.beta,
        "date": time.strftime("%Y-%m-%d"),
    }
    with open(args.out + ".tmp", "w") as stream:
        json.dump({"meta": meta, "rows": rows}, stream, indent=2)
    os.replace(args.out + ".tmp", args.out)


if __name__ == "__main__":
    main()
