r"""Rust (1987), Table IX: the bus-engine replacement model, estimated by the soft-choice likelihood.

Harold Zurcher keeps (a = 0) or replaces (a = 1) a bus engine each month. The state is the
mileage since the last replacement in 90 bins of 5000 miles; per-month utility is
``−0.001·θ₁·x`` to keep and ``−RC`` to replace, with logit shocks of scale 1 and β = 0.9999
(β = 0 is the myopic static logit). The mileage rises by j ∈ {0, 1, 2} bins a month with
probabilities estimated first from the data (the increment form, a replacement resetting to
bin 0). The data are Rust's public NFXP files as converted to a panel by econirl 0.1.1
(``data/rust1987/PROVENANCE.md``).
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

import torch_mapirl as mi
from mapirl_paper.provenance import check_sha256
from torch_mapirl.errors import FileFormatError
from torch_mapirl.estimation import estimate_transitions, increment_transitions
from torch_mapirl.studies import atomic_write_csv, atomic_write_text

__all__ = [
    "PANEL_SHA256",
    "PAPER_TABLE_IX",
    "RustRow",
    "load_panel",
    "bus_mdp",
    "estimate_rust",
    "replacement_probabilities",
    "format_table",
    "write_rows",
]

NUM_BINS = 90
#: SHA-256 of ``data/rust1987/rust_bus_original.csv`` as committed (econirl 0.1.1's file).
PANEL_SHA256 = "6248de8b06ea8e5a0a38445ac4b78ccb1a9aa845ded7464804bcb56c647ead57"
_COLUMNS = ("bus_id", "period", "mileage", "mileage_bin", "replaced", "group")

#: Rust (1987) Table IX, model 11 (linear cost, fixed point dimension 90): sample → β → numbers.
#: Group 4 as transcribed by econirl 0.1.1 (its Table IX validation); groups 1–4 at β = 0.9999 as
#: widely quoted from the paper (θ₃ there are the pooled p₀, p₁). ``None``: not transcribed.
PAPER_TABLE_IX = {
    "group 4": {
        0.9999: {
            "theta_1": 2.293, "theta_1_se": 0.639, "RC": 10.075, "RC_se": 1.582,
            "p0": 0.3919, "p1": 0.5953, "choice_ll": -163.584, "full_ll": -3304.155, "N": 4292,
        },
        0.0: {
            "theta_1": 71.5133, "theta_1_se": 13.778, "RC": 7.6358, "RC_se": 0.7197,
            "p0": 0.3919, "p1": 0.5953, "choice_ll": -165.458, "full_ll": -3306.028, "N": 4292,
        },
    },
    "groups 1-4": {
        0.9999: {
            "theta_1": 2.6275, "theta_1_se": 0.618, "RC": 9.7558, "RC_se": 1.227,
            "p0": 0.3489, "p1": 0.6394, "choice_ll": None, "full_ll": -6055.250, "N": None,
        },
        0.0: None,
    },
}  # fmt: skip

SAMPLES = {"group 4": (4,), "groups 1-4": (1, 2, 3, 4)}


@dataclass(frozen=True)
class RustRow:
    """One estimate of Table IX's model.

    Attributes:
        sample: ``"group 4"`` or ``"groups 1-4"``.
        beta: The discount β.
        transitions: ``"estimated"`` (from this panel) or ``"paper"`` (Rust's published p̂).
        theta_1, RC: The estimates (θ₁ in the paper's units, cost 0.001·θ₁ per bin).
        se_observed_theta_1, se_observed_RC: Inverse observed information.
        se_robust_theta_1, se_robust_RC: Sandwich clustered by bus.
        se_opg_theta_1, se_opg_RC: Outer product of the per-choice scores (BHHH, Rust's choice).
        p0, p1, p2: The mileage-increment probabilities used.
        choice_ll: The choice log-likelihood at the estimate.
        transition_ll: The increments' log-likelihood (0 for the paper's p̂, which are not fitted here).
        observations: Choices in the likelihood; buses: panel units.
        steps: L-BFGS steps; seconds: wall time of the fit and its standard errors.
    """

    sample: str
    beta: float
    transitions: str
    theta_1: float
    RC: float
    se_observed_theta_1: float
    se_observed_RC: float
    se_robust_theta_1: float
    se_robust_RC: float
    se_opg_theta_1: float
    se_opg_RC: float
    p0: float
    p1: float
    p2: float
    choice_ll: float
    transition_ll: float
    observations: int
    buses: int
    steps: int
    seconds: float

    def as_dict(self) -> dict:
        """The row as a plain dict (for CSV and JSON)."""
        return asdict(self)


def load_panel(path: str, groups) -> dict[str, np.ndarray]:
    """The bus-month panel of ``groups`` as columns, after checking the file's checksum.

    Args:
        path: ``data/rust1987/rust_bus_original.csv``.
        groups (Sequence[int]): Bus groups to keep (1–4).

    Returns:
        Columns ``bus_id``, ``period``, ``mileage``, ``mileage_bin``, ``replaced``, ``group``.

    Raises:
        FileNotFoundError: No file at ``path``.
        FileFormatError: The file's SHA-256 is not the committed one's, or a column is missing.
    """
    check_sha256(path, PANEL_SHA256, "Rust (1987) panel")
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    missing = [c for c in _COLUMNS if rows and c not in rows[0]]
    if missing:
        raise FileFormatError(f"{path} lacks the columns {missing}")
    columns = {c: np.array([float(r[c]) for r in rows]) for c in _COLUMNS}
    keep = np.isin(columns["group"], list(groups))
    return {c: (v[keep] if c == "mileage" else v[keep].astype(np.int64)) for c, v in columns.items()}


def bus_mdp(transitions: torch.Tensor, beta: float) -> mi.TabularMDP:
    """The 90-bin MDP with Rust's linear-cost features: keep ``−0.001·x``, replace ``−1``."""
    features = torch.zeros(NUM_BINS, 2, 2, dtype=torch.float64)
    features[:, 0, 0] = -0.001 * torch.arange(NUM_BINS, dtype=torch.float64)
    features[:, 1, 1] = -1.0
    return mi.TabularMDP(transitions, beta, features=features)


def _choices(panel: dict[str, np.ndarray]) -> mi.Demonstrations:
    """The choices of Rust's sample: every bus-month but each bus's first (STORDAT's 4292 for group 4)."""
    later = panel["period"] > 1
    table = {"id": panel["bus_id"][later], "period": panel["period"][later]}
    table.update(state=panel["mileage_bin"][later], action=panel["replaced"][later])
    return mi.Demonstrations.from_table(table)


def estimate_rust(panel: dict[str, np.ndarray], sample: str, beta: float, transitions: str = "estimated") -> RustRow:
    """Fit θ₁ and RC by maximum likelihood and report three kinds of standard error.

    Args:
        panel: From [`load_panel`][].
        sample: The row's sample name.
        beta: β.
        transitions: ``"estimated"`` (increments of this panel) or ``"paper"`` (Rust's p̂ for ``sample``).

    Returns:
        The [`RustRow`][].
    """
    moves = mi.Demonstrations.from_table(
        {"id": panel["bus_id"], "period": panel["period"], "state": panel["mileage_bin"], "action": panel["replaced"]}
    )
    start = time.perf_counter()
    if transitions == "estimated":
        first = estimate_transitions(moves, NUM_BINS, 2, form="increments", resets={1: 0})
        p, transition_ll = first.increment_probabilities, first.log_likelihood
    else:
        published = PAPER_TABLE_IX[sample][0.9999]  # the transitions do not depend on β
        p = torch.tensor(
            [published["p0"], published["p1"], 1.0 - published["p0"] - published["p1"]], dtype=torch.float64
        )
        transition_ll = 0.0
    mdp = bus_mdp(increment_transitions(p, NUM_BINS, 2, resets={1: 0}), beta)
    choices = _choices(panel)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, mi.SoftChoiceLikelihood(mdp, choices))
    result = mi.fit_map(posterior)
    observed = mi.estimate(posterior, result)  # one Laplace fit and one batch of scores serve all three
    robust = observed.with_covariance("robust")
    opg = observed.with_covariance("opg", cluster=None)
    seconds = time.perf_counter() - start
    (t1, rc), (o1, orc), (r1, rrc), (g1, grc) = (
        tuple(float(v) for v in x)
        for x in (observed.theta, observed.standard_errors, robust.standard_errors, opg.standard_errors)
    )
    return RustRow(
        sample, beta, transitions, t1, rc, o1, orc, r1, rrc, g1, grc,
        *(float(v) for v in p), observed.log_likelihood, transition_ll,
        choices.total_steps, int(np.unique(panel["bus_id"]).size), result.steps, seconds,
    )  # fmt: skip


def replacement_probabilities(row: RustRow, rc_scales=(0.5, 1.0, 1.5)) -> dict[float, np.ndarray]:
    """The counterfactual: P(replace | mileage bin) with RC scaled, θ₁ and transitions held.

    Args:
        row: A fitted row (its θ₁, RC and p̂).
        rc_scales (Sequence[float]): Multipliers of the estimated RC.

    Returns:
        Scale → ``(90,)`` replacement probability per bin.
    """
    p = torch.tensor([row.p0, row.p1, row.p2], dtype=torch.float64)
    mdp = bus_mdp(increment_transitions(p / p.sum(), NUM_BINS, 2, resets={1: 0}), row.beta)
    one = mi.Demonstrations.from_pairs([0], [0])
    likelihood = mi.SoftChoiceLikelihood(mdp, one)
    out = {}
    for scale in rc_scales:
        reward = mdp.linear_reward(torch.tensor([row.theta_1, scale * row.RC], dtype=torch.float64))
        out[scale] = likelihood.log_choice_probabilities(reward)[:, 1].exp().numpy()
    return out


def paper_cell(sample: str, beta: float, key: str):
    """The paper's number for one cell, or ``None``."""
    entry = PAPER_TABLE_IX.get(sample, {}).get(beta)
    return None if entry is None else entry.get(key)


def format_table(rows: list[RustRow]) -> str:
    """A Markdown table of our rows beside the paper's Table IX."""

    def cell(value, digits=4):
        return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"

    lines = [
        "| sample | β | transitions | N | θ₁ (SE obs / robust / OPG) | paper θ₁ (SE) | RC (SE obs / robust / OPG) "
        "| paper RC (SE) | choice log L | paper | full log L | paper | p₀, p₁ (paper) | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = PAPER_TABLE_IX.get(r.sample, {}).get(r.beta) or {}
        lines.append(
            f"| {r.sample} | {r.beta:g} | {r.transitions} | {r.observations} "
            f"| {r.theta_1:.4f} ({r.se_observed_theta_1:.3f} / {r.se_robust_theta_1:.3f} / {r.se_opg_theta_1:.3f}) "
            f"| {cell(paper.get('theta_1'))} ({cell(paper.get('theta_1_se'), 3)}) "
            f"| {r.RC:.4f} ({r.se_observed_RC:.3f} / {r.se_robust_RC:.3f} / {r.se_opg_RC:.3f}) "
            f"| {cell(paper.get('RC'))} ({cell(paper.get('RC_se'), 3)}) "
            f"| {r.choice_ll:.3f} | {cell(paper.get('choice_ll'), 3)} "
            f"| {cell(r.choice_ll + r.transition_ll if r.transitions == 'estimated' else None, 3)} "
            f"| {cell(paper.get('full_ll'), 3)} "
            f"| {r.p0:.4f}, {r.p1:.4f} ({cell(paper.get('p0'))}, {cell(paper.get('p1'))}) | {r.seconds:.2f} |"
        )
    return "\n".join(lines)


def write_rows(rows: list[RustRow], out: str) -> tuple[str, str]:
    """``rust1987.csv`` and ``rust1987.md`` under ``out``; returns their paths."""
    os.makedirs(out, exist_ok=True)
    csv_path, md_path = os.path.join(out, "rust1987.csv"), os.path.join(out, "rust1987.md")
    dicts = [r.as_dict() for r in rows]
    atomic_write_csv(csv_path, dicts, list(dicts[0]))
    atomic_write_text(md_path, format_table(rows) + "\n")
    return csv_path, md_path
