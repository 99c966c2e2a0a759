r"""Table 2's BIRL rows by NUTS: tasks, the CSV and markdown beside PolicyWalk and MAP-B, the figure."""

from __future__ import annotations

import csv
import json
import os

import torch

from mapirl_paper.paper import TABLE2_COLUMNS
from mapirl_paper.posterior import prior_settings
from mapirl_paper.posterior_fit_rows import EARLIER_ESTIMATOR, per_fit_section
from mapirl_paper.posterior_pairs import paired_section
from mapirl_paper.problems import make_problem
from torch_mapirl.inference import PosteriorSamples
from torch_mapirl.studies import Task, atomic_write_csv, atomic_write_text, read_results

__all__ = ["posterior_tasks", "write_posterior_table", "figure_gridworld", "CSV_COLUMNS"]

CSV_COLUMNS = (
    "method",
    "grid",
    "features",
    "metric",
    "mean",
    "std",
    "n",
    "paper",
    "ess_min",
    "rhat_max",
    "seconds",
    "diagnostics",
)
METRICS = ("reward_error", "value_loss")
_PRIOR_NAMES = {"gaussian": "G", "uniform": "U"}


def _fit_path(out_dir: str, prior: str, size: int, features: int, seed: int, suffix: str = "json") -> str:
    return os.path.join(
        out_dir, "fits", f"BIRL-{_PRIOR_NAMES[prior]}", f"{size}x{size}-d{features}", f"seed{seed}.{suffix}"
    )


def posterior_tasks(
    out_dir: str, *, columns=None, priors=("gaussian", "uniform"), seeds=range(10), settings: dict | None = None
) -> list[Task]:
    """One task per (prior, column, training set); ``columns`` are ``(N, M)`` pairs (all six by default).

    ``settings`` override the sampler's `NUTS_SETTINGS`; a BIRL-U fit whose ``settings`` name no
    kernel runs elliptical slices with one block per coordinate (`prior_settings`).
    """
    columns = [(n, m) for n, m, _ in TABLE2_COLUMNS] if columns is None else columns
    tasks = []
    for prior in priors:
        for size, block in columns:
            features = (size // block) ** 2
            for seed in seeds:
                arguments = {
                    "prior": prior,
                    "size": size,
                    "block": block,
                    "seed": seed,
                    "settings": prior_settings(prior, features, settings),
                }
                cost = features * size * size
                path = _fit_path(out_dir, prior, size, features, seed)
                # the draws travel back with the result: ``seed<k>.pt`` beside ``seed<k>.json``
                files = {"files_argument": "draws_dir", "files_to": os.path.dirname(path)}
                tasks.append(Task(path, "mapirl_paper.posterior:fit_nuts_cell", arguments, cost, **files))
    return tasks


def _mean_std(values: list[float]) -> tuple[float, float]:
    tensor = torch.tensor(values, dtype=torch.float64)
    return float(tensor.mean()), float(tensor.std()) if len(values) > 1 else 0.0


def _rows(records: list[dict]) -> list[dict]:
    cells: dict[tuple, list[dict]] = {}
    for record in records:
        cells.setdefault((record["method"], record["grid"], record["features"]), []).append(record)
    rows = []
    for (method, grid, features), group in sorted(cells.items()):
        for metric in METRICS:
            pairs = (
                (method, [r[metric] for r in group]),
                (f"MAP-B-{method[5]} (same sets)", [r["map"][metric] for r in group]),
            )
            for name, values in pairs:
                mean, std = _mean_std(values)
                rows.append(
                    {
                        "method": name,
                        "grid": grid,
                        "features": features,
                        "metric": metric,
                        "mean": f"{mean:.4f}",
                        "std": f"{std:.4f}",
                        "n": len(values),
                        "paper": "",
                        "ess_min": f"{min(r['ess_min'] for r in group):.1f}" if name == method else "",
                        "rhat_max": f"{max(r['rhat_max'] for r in group):.4f}" if name == method else "",
                        "seconds": f"{_mean_std([r['seconds'] for r in group])[0]:.1f}" if name == method else "",
                        "diagnostics": _estimators(group) if name == method else "",
                    }
                )
    return rows


def _estimators(group: list[dict]) -> str:
    """``rank-normalized`` when every fit's R-hat and ESS came from today's estimators, else ``earlier``."""
    return "rank-normalized" if all(r.get("sampler", {}).get("diagnostics") for r in group) else "earlier"


def _kept_rows(csv_path: str, rows: list[dict]) -> list[dict]:
    """The rows of an existing CSV whose cells have no fits in this run (a table grows by cells).

    A cell is its sampler's method (``BIRL-G (NUTS)`` and the MAP on its sets), grid and ``d``:
    a cell with fits here is written from them alone, so a rerun replaces what it redoes.
    """
    if not os.path.exists(csv_path):
        return []
    redone = {(_sampler_of(r["method"]), r["grid"], str(r["features"])) for r in rows}
    with open(csv_path) as handle:
        return [r for r in csv.DictReader(handle) if (_sampler_of(r["method"]), r["grid"], r["features"]) not in redone]


def _sampler_of(method: str) -> str:
    """``BIRL-G`` for ``BIRL-G (NUTS)`` and ``MAP-B-G (same sets)``: the prior's letter names the cell's sampler."""
    return "BIRL-" + method.split(" ")[0][-1]


def _table2_reference(path: str = "results/table2.csv") -> dict:
    """``{(method, grid, features, metric): (mean, std, n, paper)}`` of the recorded Table 2."""
    if not os.path.exists(path):
        return {}
    with open(path) as handle:
        return {
            (r["method"], r["grid"], int(r["features"]), r["metric"]): (r["mean"], r["std"], r["n"], r["paper"])
            for r in csv.DictReader(handle)
        }


def write_posterior_table(out_dir: str, *, csv_path: str = "results/table2_posterior.csv") -> str:
    """Write the CSV and ``table2_posterior.md`` from the finished fits; returns the markdown.

    The markdown ends with `paired_section` (the posterior mean against the MAP, set by set) and
    `per_fit_section` (every fit's shape, diagnostics and scores).
    """
    paths = [os.path.join(root, name) for root, _, names in os.walk(os.path.join(out_dir, "fits")) for name in names]
    records = list(read_results(sorted(p for p in paths if p.endswith(".json"))).values())
    rows = _rows(records)
    rows = _kept_rows(csv_path, rows) + rows
    atomic_write_csv(csv_path, rows, CSV_COLUMNS)
    reference = _table2_reference()
    lines = [
        "| method | grid | d | metric | ours (mean ± std, n) | ESS min | R-hat max | s per fit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        mark = (
            EARLIER_ESTIMATOR
            if row["method"].startswith("BIRL-") and row.get("diagnostics") != "rank-normalized"
            else ""
        )
        lines.append(
            f"| {row['method']} | {row['grid']} | {row['features']} | {row['metric']} | {row['mean']} ± {row['std']} "
            f"({row['n']}) | {row['ess_min']}{mark} | {row['rhat_max']}{mark} | {row['seconds']} |"
        )
        method = row["method"]
        if method.startswith("BIRL-"):  # a sampler's row: PolicyWalk's and the MAP's from table2.csv beside it
            for other in (method.split(" (")[0], "MAP-B-" + method[5]):
                key = (other, row["grid"], int(row["features"]), row["metric"])
                if key in reference:
                    mean, std, n, paper = reference[key]
                    lines.append(
                        f"| {other} (table2.csv) | {row['grid']} | {row['features']} | {row['metric']} | "
                        f"{mean} ± {std} ({n}; paper {paper or 'n.a.'}) | | | |"
                    )
    if any(EARLIER_ESTIMATOR in line for line in lines[2:]):
        lines += [
            "",
            f"{EARLIER_ESTIMATOR} R-hat and ESS by the estimators before issue 36 "
            "(see the note above every fit's row).",
        ]
    markdown = "\n".join(lines) + "\n"
    for section in (paired_section(records), per_fit_section(records)):
        markdown += "\n" + section if section else ""
    atomic_write_text(os.path.splitext(csv_path)[0] + ".md", markdown)
    return markdown


def figure_gridworld(out_dir: str, *, path: str = "results/posterior_gridworld24.png", seed: int = 0) -> str:
    """Per-state posterior probability of the expert's action and the reward's posterior std (24×24, d = 36).

    Reads the BIRL-G (NUTS) draws of training set ``seed`` written by the table2 study.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = PosteriorSamples.load(_fit_path(out_dir, "gaussian", 24, 36, seed, "pt"))
    problem = make_problem("gridworld", size=24, block=4, seed=seed)
    mdp = problem.mdp
    probabilities = samples.action_probabilities(mdp, thin=2)
    expert = mdp.linear_reward(problem.true_weight)
    from torch_mapirl.metrics import optimal_policy

    expert_policy = optimal_policy(mdp, expert)
    expert_probability = probabilities.gather(1, expert_policy[:, None]).squeeze(1).reshape(24, 24)
    rewards = torch.stack([mdp.linear_reward(theta) for theta in samples.samples.reshape(-1, 36)])
    reward_std = rewards.std(0).reshape(24, 24)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    for axis, data, title in (
        (axes[0], expert_probability, "P(expert's action is optimal | X)"),
        (axes[1], reward_std, "posterior std of R(s)"),
    ):
        image = axis.imshow(data.numpy(), cmap="viridis")
        axis.set_title(title)
        axis.set_xticks([])
        axis.set_yticks([])
        figure.colorbar(image, ax=axis, fraction=0.046)
    figure.suptitle(f"24×24 gridworld, d = 36, BIRL-G by NUTS ({samples.num_chains}×{samples.num_draws} draws)")
    figure.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    summary = {
        "path": path,
        "mean_expert_action_probability": float(expert_probability.mean()),
        "states_below_half": int((expert_probability < 0.5).sum()),
    }
    atomic_write_text(os.path.join(out_dir, "figure.json"), json.dumps(summary, indent=1) + "\n")
    return json.dumps(summary)
