"""Reproduce Figure 2 and the caching claim: BIRL vs MAP-B error against CPU time (24×24, d = 36, 144).

For each training set and d, MAP-B (fit_map, region cache) and BIRL (PolicyWalk's running
posterior mean) record their error against the seconds since their start; the curves go to
``results/figure2.png`` (‖w*−w^L‖₂ and V*−V^L against CPU seconds, log scale) and the numbers to
``results/figure2.json`` / ``results/figure2.md``. Then MAP-B is timed to convergence with the
region cache, with warm-started policy iteration and with cold policy iteration (the paper:
1.5–4.2× from caching). Every fit is one resumable task (``results/figure2/``).

    python scripts/reproduce_timing.py                 # 5 sets, both d, Gaussian prior
    python scripts/reproduce_timing.py --sets 2 --samples 2000 --prior uniform
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import torch

from torch_mapirl.studies import (
    Task,
    add_study_arguments,
    atomic_write_text,
    describe_backend,
    positive_int,
    read_results,
    run_study,
)

WORKER = "mapirl_paper.timing:trace_task"
COLUMNS = ((24, 4), (24, 2))


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--sets", type=positive_int, default=5, help="training sets (seeds 0..n-1)")
    p.add_argument("--prior", choices=["gaussian", "uniform"], default="gaussian", help="MAP-B's prior")
    p.add_argument("--beta", type=float, default=100.0, help="Boltzmann β (Table 2's)")
    p.add_argument("--samples", type=int, default=10_000, help="PolicyWalk chain length (Table 2's)")
    p.add_argument("--out", default="results", help="results folder")
    add_study_arguments(p, 1, "worker processes (1 keeps the timings free of contention)")
    p.add_argument("--no-plot", action="store_true", help="skip Figure 2's PNG (no matplotlib needed)")
    return p.parse_args(argv)


def tasks(args) -> list[Task]:
    """One task per column, training set and kind (``BIRL``, ``MAP-B``, ``cache``)."""
    folder = os.path.join(args.out, "figure2", args.prior)
    out = []
    for size, block in COLUMNS:
        d = (size // block) ** 2
        for seed in range(args.sets):
            for kind, cost in (("BIRL", 10.0), ("MAP-B", 1.0), ("cache", 2.0)):
                path = os.path.join(folder, f"d{d}", f"{kind}-seed{seed}.json")
                arguments = {
                    "kind": kind,
                    "size": size,
                    "block": block,
                    "seed": seed,
                    "prior": args.prior,
                    "beta": args.beta,
                    "samples": args.samples,
                }
                out.append(Task(path, WORKER, arguments, cost))
    return out


def summarize(records: list[dict]) -> dict:
    """Per d: mean final metrics and seconds of MAP-B and BIRL, and the cache speed-ups."""
    summary = {}
    for d in sorted({(r["size"] // r["block"]) ** 2 for r in records}):
        mine = [r for r in records if (r["size"] // r["block"]) ** 2 == d]
        row = {}
        for kind in ("MAP-B", "BIRL"):
            runs = [r for r in mine if r["kind"] == kind]
            if runs:
                row[kind] = {
                    "sets": len(runs),
                    "seconds": statistics.fmean(r["total_seconds"] for r in runs),
                    "reward_error": statistics.fmean(r["reward_error"][-1] for r in runs),
                    "value_loss": statistics.fmean(r["value_loss"][-1] for r in runs),
                }
        caches = [r["modes"] for r in mine if r["kind"] == "cache"]
        if caches:
            seconds = {m: sum(c[m]["seconds"] for c in caches) for m in ("cold", "warm", "cached")}
            row["cache"] = {
                "sets": len(caches),
                **{f"{m}_seconds": s / len(caches) for m, s in seconds.items()},
                "speedup_vs_cold": seconds["cold"] / seconds["cached"],
                "speedup_vs_warm": seconds["warm"] / seconds["cached"],
                "per_set_vs_cold": [c["cold"]["seconds"] / c["cached"]["seconds"] for c in caches],
                "solves": {m: statistics.fmean(c[m]["solves"] for c in caches) for m in seconds},
                "factorizations": {m: statistics.fmean(c[m]["factorizations"] for c in caches) for m in seconds},
            }
        summary[d] = row
    return summary


def markdown(summary: dict, prior: str) -> str:
    """The summary as Markdown: per-method error and seconds, then the cache speed-ups."""
    lines = [
        f"# Figure 2 as measured (24×24, {prior} prior)",
        "",
        "| d | method | sets | seconds per fit | final ‖w*−w^L‖₂ | final V*−V^L |",
        "|---|---|---|---|---|---|",
    ]
    for d, row in summary.items():
        for kind in ("MAP-B", "BIRL"):
            if kind in row:
                m = row[kind]
                lines.append(
                    f"| {d} | {kind} | {m['sets']} | {m['seconds']:.2f} | {m['reward_error']:.3f} "
                    f"| {m['value_loss']:.3f} |"
                )
    lines += [
        "",
        "MAP-B to convergence by solve mode (mean seconds per fit; speed-up = total cold or warm / "
        "total cached; paper: 1.5–4.2× from caching):",
        "",
        "| d | cold | warm | cached | cached vs cold | cached vs warm | per set vs cold | factorizations "
        "cold / warm / cached |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d, row in summary.items():
        if "cache" in row:
            c = row["cache"]
            per = ", ".join(f"{x:.2f}" for x in c["per_set_vs_cold"])
            f = c["factorizations"]
            lines.append(
                f"| {d} | {c['cold_seconds']:.3f} | {c['warm_seconds']:.3f} | {c['cached_seconds']:.3f} "
                f"| {c['speedup_vs_cold']:.2f}× | {c['speedup_vs_warm']:.2f}× | {per} "
                f"| {f['cold']:.0f} / {f['warm']:.0f} / {f['cached']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def plot(records: list[dict], path: str) -> None:
    """Plot each record's error curves against CPU seconds, one column per d, to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = sorted({(r["size"] // r["block"]) ** 2 for r in records})
    fig, axes = plt.subplots(2, len(ds), figsize=(5.5 * len(ds), 7), squeeze=False)
    colors = {"MAP-B": "tab:blue", "BIRL": "tab:red"}
    for column, d in enumerate(ds):
        for row, metric in enumerate(("reward_error", "value_loss")):
            ax = axes[row][column]
            for r in records:
                if r["kind"] in colors and (r["size"] // r["block"]) ** 2 == d:
                    seconds = [max(s, 1e-4) for s in r["seconds"]]
                    ax.plot(
                        seconds,
                        r[metric],
                        color=colors[r["kind"]],
                        alpha=0.6,
                        lw=1,
                        label=r["kind"] if r["seed"] == 0 else None,
                    )
            ax.set_xscale("log")
            ax.set_xlabel("CPU seconds")
            ax.set_ylabel("‖w*−w^L‖₂" if metric == "reward_error" else "V*−V^L")
            if metric == "value_loss":
                ax.set_yscale("symlog", linthresh=0.1)
                ax.set_ylim(bottom=0)
            ax.set_title(f"24×24, d = {d}")
            ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    """Run the Figure 2 study and write its results; returns the summary."""
    args = parse(argv)
    # single-threaded timings, as the benchmarks (worker processes get this from the study runner)
    torch.set_num_threads(1)
    study = tasks(args)
    done = sum(os.path.exists(t.path) for t in study)
    print(f"Figure 2: {len(study)} fits ({done} already done) on {describe_backend(args)}", flush=True)
    start = time.perf_counter()
    run_study(study, args)
    print(f"fits finished in {time.perf_counter() - start:.0f} s", flush=True)
    records = list(read_results([t.path for t in study]).values())
    summary = summarize(records)
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, "figure2" if args.prior == "gaussian" else f"figure2-{args.prior}")
    atomic_write_text(stem + ".json", json.dumps({"summary": summary, "records": records}, indent=1) + "\n")
    text = markdown(summary, args.prior)
    atomic_write_text(stem + ".md", text)
    if not args.no_plot:
        try:
            plot(records, stem + ".png")
            print(f"figure: {stem}.png")
        except ImportError:
            print("matplotlib is not installed: no figure (pip install -e '.[plot]')")
    print(text)
    return summary


if __name__ == "__main__":
    main()
