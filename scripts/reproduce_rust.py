"""Reproduce Rust (1987) Table IX: bus-engine replacement by the soft-choice likelihood, with standard errors.

Group 4 (37 GMC A5308 buses, 1975) and the pooled groups 1–4, at β = 0.9999 and β = 0, each with
the mileage transitions estimated from the panel and with Rust's published p̂. Every row reports
θ₁ and RC with three standard errors (inverse observed information, sandwich clustered by bus,
and the outer product of scores that Rust reports), the choice and full log-likelihoods and the
number of choices, beside the paper's Table IX. Writes ``results/rust1987.csv``,
``results/rust1987.md`` and ``results/rust1987_counterfactual.png`` (the predicted replacement
probability by mileage when the replacement cost is scaled).

    python scripts/reproduce_rust.py
    python scripts/reproduce_rust.py --no-plot --samples "group 4"
"""

from __future__ import annotations

import argparse
import os

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)
import numpy as np

from mapirl_paper.rust1987 import (
    PAPER_TABLE_IX,
    SAMPLES,
    estimate_rust,
    format_table,
    load_panel,
    replacement_probabilities,
    write_rows,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANEL = os.path.join(ROOT, "data", "rust1987", "rust_bus_original.csv")
RC_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)


def parse(argv=None) -> argparse.Namespace:
    """Parse the command line."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--samples", nargs="+", choices=list(SAMPLES), default=list(SAMPLES), help="bus groups")
    p.add_argument("--betas", nargs="+", type=float, default=[0.9999, 0.0], help="discount factors β in [0, 1)")
    p.add_argument("--panel", default=PANEL, help="the bus-month panel (checked against its SHA-256)")
    p.add_argument("--out", default=os.path.join(ROOT, "results"), help="results folder")
    p.add_argument("--no-plot", action="store_true", help="skip the counterfactual figure (no matplotlib needed)")
    args = p.parse_args(argv)
    bad = [b for b in args.betas if not 0.0 <= b < 1.0]
    if bad:
        p.error(f"--betas must lie in [0, 1); got {bad[0]}")
    return args


def counterfactual(row, panel, out: str) -> str:
    """P(replace | mileage) for RC scaled by RC_SCALES, beside the panel's replacement frequencies."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = replacement_probabilities(row, RC_SCALES)
    miles = 5.0 * np.arange(curves[1.0].size)  # thousands of miles at each bin's lower edge
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for scale, curve in curves.items():
        ax.plot(miles, curve, lw=2.2 if scale == 1.0 else 1.2, label=f"RC × {scale:g} = {scale * row.RC:.2f}")
    bins, replaced = panel["mileage_bin"], panel["replaced"]
    seen = np.bincount(bins, minlength=curves[1.0].size)
    counts = np.bincount(bins, weights=replaced, minlength=curves[1.0].size)
    enough = seen >= 20
    ax.scatter(miles[enough], counts[enough] / seen[enough], s=14, c="k", label="panel frequency (≥ 20 bus-months)")
    ax.set(xlim=(0, 450), ylim=(0, None), xlabel="mileage since last replacement (thousand miles)")
    ax.set(ylabel="P(replace | mileage)", title=f"Rust (1987) {row.sample}, β = {row.beta:g}: counterfactual RC")
    ax.legend(fontsize=8)
    path = os.path.join(out, "rust1987_counterfactual.png")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> None:
    """Estimate every row, print it beside the paper, write the files."""
    args = parse(argv)
    rows, panels = [], {}
    for sample in args.samples:
        panels[sample] = load_panel(args.panel, SAMPLES[sample])
        for beta in args.betas:
            # at β = 0 the choice is static: the transitions cannot matter, so one row suffices
            for transitions in ("estimated", "paper") if beta > 0 else ("estimated",):
                row = estimate_rust(panels[sample], sample, beta, transitions)
                rows.append(row)
                paper = PAPER_TABLE_IX[sample].get(beta) or {}
                print(
                    f"{sample:>10} β={beta:<6g} {transitions:>9}: "
                    f"θ₁ {row.theta_1:.4f} (OPG SE {row.se_opg_theta_1:.3f}; "
                    f"paper {paper.get('theta_1', '—')} ({paper.get('theta_1_se', '—')}))  RC {row.RC:.4f} "
                    f"(OPG SE {row.se_opg_RC:.3f}; paper {paper.get('RC', '—')} ({paper.get('RC_se', '—')}))  "
                    f"log L {row.choice_ll:.3f} (paper {paper.get('choice_ll', '—')}) on {row.observations} choices "
                    f"in {row.seconds:.2f} s",
                    flush=True,
                )
    csv_path, md_path = write_rows(rows, args.out)
    print(format_table(rows))
    print(f"wrote {csv_path} and {md_path}")
    if not args.no_plot:
        first = rows[0]
        print(f"wrote {counterfactual(first, panels[first.sample], args.out)}")


if __name__ == "__main__":
    main()
