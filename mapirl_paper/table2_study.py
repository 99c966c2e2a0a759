r"""The Table 2 study: 10 methods × 6 columns × 10 training sets, resumable and parallel.

The setting is in docs/math.md, The gridworld of Table 2.
Each fit is a [`Task`][torch_mapirl.studies.Task] whose result is
``<out>/table2/fits/<method>/<grid>-d<d>/seed<k>.json``; its TensorBoard run goes to
``<runs>/table2/gridworld<grid>-d<d>/<method>/seed<k>/``. [`write_table2`][] turns whatever
results exist into ``table2.csv`` (columns ``method,grid,features,metric,mean,std,n,paper``) and
``table2.md`` (ours beside the paper's, mean ± std).
"""

from __future__ import annotations

import math
import os
import statistics

from mapirl_paper.paper import TABLE2, TABLE2_COLUMNS
from mapirl_paper.problems import make_problem
from mapirl_paper.table2 import METHODS, fit_method, method_seconds_hint
from torch_mapirl import metrics
from torch_mapirl.fitting import write_series
from torch_mapirl.studies import RunDirectory, Task, atomic_write_csv, atomic_write_text, read_results

__all__ = ["fit_cell", "table2_tasks", "write_table2", "check_claims", "CSV_COLUMNS", "METRICS", "CLAIMS"]

CSV_COLUMNS = ("method", "grid", "features", "metric", "mean", "std", "n", "paper")
METRICS = ("reward_error", "value_loss")


def _cell_name(size: int, features: int) -> str:
    return f"{size}x{size}-d{features}"


def fit_cell(
    method: str, size: int, block: int, seed: int, runs_root: str | None = None, overrides: dict | None = None
) -> dict:
    """Fit ``method`` to training set ``seed`` of a gridworld column; returns its result record.

    The record holds the metrics (``reward_error``, ``value_loss``, ``policy_disagreement``),
    the cost (``seconds``, ``steps``, ``solves``), the learned and true weights and the
    hyperparameter overrides, so that a table can be rebuilt from the records alone.
    """
    problem = make_problem("gridworld", size=size, block=block, seed=seed)
    run = None
    if runs_root is not None:
        # a task owns its folder: a rerun of an unfinished fit replaces what it left
        run = RunDirectory(runs_root, "table2", problem.name, method, seed, overwrite=True)
    is_map = method in ("PlainPM", "MaxEnt") or method.startswith("MAP-")
    fit = fit_method(method, problem, log_dir=run.path if (run is not None and is_map) else None, overrides=overrides)
    learned = problem.mdp.linear_reward(fit.weight)
    record = {
        "method": method,
        "grid": f"{size}x{size}",
        "features": problem.mdp.num_features,
        "seed": seed,
        "reward_error": metrics.reward_error(problem.true_weight, fit.weight),
        "value_loss": metrics.value_loss(problem.mdp, problem.true_reward, learned),
        "policy_disagreement": metrics.policy_disagreement(problem.mdp, problem.true_reward, learned),
        "seconds": fit.seconds,
        "steps": fit.steps,
        "solves": fit.solves,
        "extra": fit.extra,
        "overrides": overrides or {},
        "weight": fit.weight.tolist(),
        "true_weight": problem.true_weight.tolist(),
    }
    if run is not None:
        if not is_map:
            final = {k: record[k] for k in ("reward_error", "value_loss", "policy_disagreement")}
            tag = "train/log_posterior" if method.startswith("BIRL") else "train/objective"
            write_series(run.path, {tag: fit.history}, final=final, hparams={"method": method, **(overrides or {})})
        run.write_json("summary.json", {k: v for k, v in record.items() if k not in ("weight", "true_weight")})
    return record


def table2_tasks(
    out_dir: str,
    *,
    methods=METHODS,
    columns=TABLE2_COLUMNS,
    seeds=range(10),
    runs_root: str | None = "runs",
    overrides: dict | None = None,
) -> list[Task]:
    """The study's tasks; ``columns`` are ``(N, M, d)`` triples as in Table 2."""
    tasks = []
    for method in methods:
        for size, block, features in columns:
            for seed in seeds:
                path = os.path.join(out_dir, "fits", method, _cell_name(size, features), f"seed{seed}.json")
                arguments = {
                    "method": method,
                    "size": size,
                    "block": block,
                    "seed": seed,
                    "runs_root": runs_root,
                    "overrides": overrides,
                }
                cost = method_seconds_hint(method, features, size * size)
                # the TensorBoard run is written in the worker's scratch folder and lands under
                # runs_root on the driver, so no storage has to be shared with the workers
                files = {"files_argument": "runs_root", "files_to": runs_root} if runs_root is not None else {}
                tasks.append(Task(path, "mapirl_paper.table2_study:fit_cell", arguments, cost, **files))
    return tasks


def _paper_value(method: str, metric: str, grid: str, features: int) -> float | None:
    for column, (size, _, d) in enumerate(TABLE2_COLUMNS):
        if (f"{size}x{size}", d) == (grid, features) and method in TABLE2[metric]:
            return TABLE2[metric][method][column]
    return None


def _summarize(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def write_table2(tasks: list[Task], out_dir: str) -> list[dict]:
    """Aggregate the finished tasks into ``table2.csv`` and ``table2.md`` under ``out_dir``.

    Every (method, column) of ``tasks`` gets a row per metric; a cell without results has an
    empty ``mean``. The standard deviation is the sample std over training sets.

    Returns:
        The CSV rows.
    """
    records = read_results([t.path for t in tasks])
    cells: dict[tuple, list[dict]] = {}
    order: list[tuple] = []
    for task in tasks:
        a = task.arguments
        key = (a["method"], f"{a['size']}x{a['size']}", (a["size"] // a["block"]) ** 2)
        if key not in cells:
            cells[key] = []
            order.append(key)
        if task.path in records:
            cells[key].append(records[task.path])
    rows = []
    for method, grid, features in order:
        found = cells[(method, grid, features)]
        for metric in METRICS:
            mean, std = _summarize([r[metric] for r in found])
            paper = _paper_value(method, metric, grid, features)
            rows.append(
                {
                    "method": method,
                    "grid": grid,
                    "features": features,
                    "metric": metric,
                    "mean": "" if mean is None else f"{mean:.4f}",
                    "std": "" if std is None else f"{std:.4f}",
                    "n": len(found),
                    "paper": "" if paper is None else f"{paper:.2f}",
                }
            )
    atomic_write_csv(os.path.join(out_dir, "table2.csv"), rows, CSV_COLUMNS)
    atomic_write_text(os.path.join(out_dir, "table2.md"), _markdown(rows, cells, order))
    return rows


def _markdown(rows: list[dict], cells: dict, order: list[tuple]) -> str:
    columns = list(dict.fromkeys((grid, features) for _, grid, features in order))
    methods = list(dict.fromkeys(method for method, _, _ in order))
    by_key = {(r["method"], r["grid"], r["features"], r["metric"]): r for r in rows}
    titles = {"reward_error": "‖w* − w^L‖₂", "value_loss": "V* − V^L"}
    lines = [
        "# Table 2 as measured",
        "",
        "Each cell: ours, mean ± sample std over the training sets (n), then the paper's value in brackets.",
        "",
    ]
    for metric in METRICS:
        lines += [
            f"## {titles[metric]}",
            "",
            "| method | " + " | ".join(f"{g}, d={d}" for g, d in columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for method in methods:
            entries = []
            for grid, features in columns:
                row = by_key.get((method, grid, features, metric))
                if row is None:
                    entries.append("")
                    continue
                paper = row["paper"] or "n.a."
                ours = "not run" if row["mean"] == "" else f"{float(row['mean']):.2f} ± {float(row['std']):.2f}"
                n = "" if row["mean"] == "" else f" (n={row['n']})"
                entries.append(f"{ours}{n} [{paper}]")
            lines.append(f"| {method} | " + " | ".join(entries) + " |")
        lines.append("")
    claims = check_claims(rows)
    if claims:
        mark = {True: "yes", False: "**no**", None: "–"}
        lines += [
            "## The paper's qualitative claims (its Section 5), per column",
            "",
            "yes = the first method's mean is lower; in brackets the same comparison on the paper's numbers.",
            "",
            "| claim | " + " | ".join(f"{g}, d={d}" for g, d in columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for name in dict.fromkeys(c["claim"] for c in claims):
            found = {(c["grid"], c["features"]): c for c in claims if c["claim"] == name}
            marks = [
                f"{mark[found[k]['holds']]} [{mark[found[k]['paper_holds']]}]" if k in found else "" for k in columns
            ]
            lines.append(f"| {name} | " + " | ".join(marks) + " |")
        lines.append("")
    lines += [
        "## Cost per fit (seconds, mean over sets)",
        "",
        "| method | " + " | ".join(f"{g}, d={d}" for g, d in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for method in methods:
        entries = []
        for grid, features in columns:
            found = cells.get((method, grid, features), [])
            entries.append("" if not found else f"{statistics.fmean(r['seconds'] for r in found):.2f}")
        lines.append(f"| {method} | " + " | ".join(entries) + " |")
    lines.append("")
    return "\n".join(lines)


#: The paper's qualitative claims (its Section 5) as (name, metric, better method, worse method) comparisons of means.
CLAIMS = (
    ("MMP has a poor V gap (worse than MAP-B-G)", "value_loss", "MAP-B-G", "MMP"),
    ("NatPM has a poor V gap (worse than MAP-B-G)", "value_loss", "MAP-B-G", "NatPM"),
    ("MAP-B beats BIRL (Gaussian prior), ‖w*−w^L‖", "reward_error", "MAP-B-G", "BIRL-G"),
    ("MAP-B beats BIRL (Gaussian prior), V gap", "value_loss", "MAP-B-G", "BIRL-G"),
    ("MAP-B beats BIRL (uniform prior), ‖w*−w^L‖", "reward_error", "MAP-B-U", "BIRL-U"),
    ("MAP-B beats BIRL (uniform prior), V gap", "value_loss", "MAP-B-U", "BIRL-U"),
    ("Gaussian beats uniform: MAP-J-G vs PlainPM, ‖w*−w^L‖", "reward_error", "MAP-J-G", "PlainPM"),
    ("Gaussian beats uniform: MAP-J-G vs PlainPM, V gap", "value_loss", "MAP-J-G", "PlainPM"),
    ("Gaussian beats uniform: MAP-E-G vs MaxEnt, ‖w*−w^L‖", "reward_error", "MAP-E-G", "MaxEnt"),
    ("Gaussian beats uniform: MAP-E-G vs MaxEnt, V gap", "value_loss", "MAP-E-G", "MaxEnt"),
    ("Gaussian beats uniform: BIRL-G vs BIRL-U, ‖w*−w^L‖", "reward_error", "BIRL-G", "BIRL-U"),
    ("Gaussian beats uniform: BIRL-G vs BIRL-U, V gap", "value_loss", "BIRL-G", "BIRL-U"),
    ("Gaussian beats uniform: MAP-B-G vs MAP-B-U, ‖w*−w^L‖", "reward_error", "MAP-B-G", "MAP-B-U"),
    ("Gaussian beats uniform: MAP-B-G vs MAP-B-U, V gap", "value_loss", "MAP-B-G", "MAP-B-U"),
)


def check_claims(rows: list[dict]) -> list[dict]:
    """Evaluate `CLAIMS` per column on measured rows (and on the paper's values).

    Returns:
        One dict per claim and column with ``holds`` (ours; ``None`` if a cell is missing),
        ``paper_holds`` (the same comparison on the paper's numbers; ``None`` for "n.a.") and the
        two means.
    """
    by_key = {(r["method"], r["grid"], r["features"], r["metric"]): r for r in rows}
    columns = list(dict.fromkeys((r["grid"], r["features"]) for r in rows))
    out = []
    for name, metric, better, worse in CLAIMS:
        for grid, features in columns:
            a, b = by_key.get((better, grid, features, metric)), by_key.get((worse, grid, features, metric))
            if a is None or b is None:
                continue
            ours = None if "" in (a["mean"], b["mean"]) else float(a["mean"]) < float(b["mean"])
            paper = None if "" in (a["paper"], b["paper"]) else float(a["paper"]) < float(b["paper"])
            out.append(
                {
                    "claim": name,
                    "grid": grid,
                    "features": features,
                    "holds": ours,
                    "paper_holds": paper,
                    "better": a["mean"],
                    "worse": b["mean"],
                }
            )
    return out


def is_number(text: str) -> bool:
    """True for a CSV field that parses as a finite float (used by tests and the docs)."""
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False
