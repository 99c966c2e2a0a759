"""MAP-B-G fits against the number of states: time, evaluations, factorizations and peak memory.

    python benchmarks/scale.py                       # 24², 32², 100² (about 3 minutes)
    python benchmarks/scale.py --sizes 24 32 100 316 # + 10⁵ states (about 12 minutes more)
    python benchmarks/scale.py --solve-only 1000     # 10⁶ states: one cold policy iteration
    python benchmarks/scale.py --sizes 24 --block 2  # 24² with d = 144

The paper's gridworld with 4×4 blocks of features, training set 0, β = 100, the Gaussian box
prior, single-threaded. Every measurement runs in a fresh process, so its peak resident
memory (``ru_maxrss``) is its own. Three implementations on the same data from the same start:

* **ours**: ``fit_map`` (L-BFGS, the region cache of Algorithm 1);
* **plain scipy**: the same objective written with NumPy/SciPy, with no torch and no cache:
  ``splu`` at every policy-iteration step (warm-started from the previous evaluation's policy),
  the adjoint by a transposed solve, and ``scipy.optimize.minimize(method="L-BFGS-B")`` with
  the box as bounds. It runs on the sizes of ``--scipy-sizes``. The script checks that it is the
  same objective: ours evaluated at scipy's optimum must agree to 1e-6;
* **imitation**: one MCE IRL iteration of ``imitation`` (the peer), when ``--imitation-python``
  points at its venv (see ``maxent_vs_imitation.py``); it needs a dense ``(S, A, S)``
  transition array, so it stops where that does not fit.

Results: a markdown table on stdout, ``benchmarks/results/scale.json`` and, with matplotlib,
``benchmarks/results/scale.png`` (log-log cost against states).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import _harness  # noqa: F401  (puts the paper's harness, mapirl_paper, on the path)

HERE = os.path.dirname(os.path.abspath(__file__))
BETA = 100.0
BLOCK = int(os.environ.get("SCALE_BLOCK", "4"))  # set by --block for the measuring subprocesses
# set by --fit-limit: seconds a fit of ours may run (fit_map's timeout_sec); empty for none
FIT_LIMIT = float(os.environ.get("SCALE_FIT_LIMIT") or "inf")
# set by --presweeps: OptimalQ's presweeps for the fits of ours ("auto" unless given)
PRESWEEPS = os.environ.get("SCALE_PRESWEEPS") or "auto"


def _peak_gb() -> float:
    # VmHWM belongs to this process's address space; ru_maxrss would also count what a forking
    # parent held before the exec (Linux carries it over)
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _problem(size: int):
    import torch

    from mapirl_paper import build_posterior, make_problem

    torch.set_num_threads(1)
    problem = make_problem("gridworld", size=size, block=BLOCK, seed=0)
    return problem, build_posterior(problem, "boltzmann", "gaussian", beta=BETA)


def measure_ours(size: int, presweeps: int | str = PRESWEEPS) -> dict:
    """``fit_map`` to convergence (at most 500 steps, and ``FIT_LIMIT`` seconds)."""
    from mapirl_paper.timing import warm_up
    from torch_mapirl import fit_map

    warm_up()  # the first solve pays for lazy imports and allocator growth (not counted)
    start = time.perf_counter()
    problem, posterior = _problem(size)  # the true reward's solve and the demonstrations
    problem_seconds = time.perf_counter() - start
    if presweeps != "auto":
        posterior.likelihood.optimal_q.presweeps = int(presweeps)
    trace = []  # (seconds, log posterior) after every step: how far a time-limited fit got

    def record(info) -> None:
        trace.append((round(info.elapsed, 3), info.log_posterior))

    start = time.perf_counter()
    limit = None if FIT_LIMIT == float("inf") else FIT_LIMIT
    result = fit_map(posterior, max_steps=500, timeout_sec=limit, callback=record)
    seconds = time.perf_counter() - start
    info = result.solver
    return {
        "problem_seconds": problem_seconds,
        "trace": trace,
        "seconds": seconds,
        "steps": result.steps,
        "evaluations": info.hits + info.misses,
        "factorizations": info.factorizations,
        "hits": info.hits,
        "sweeps": info.sweeps,
        "log_posterior": float(result.log_posterior),
        "status": result.status.name,
        "peak_gb": _peak_gb(),
        "held_gb": info.held_bytes / 2**30,
    }


def _scipy_csr(matrix):
    import scipy.sparse as sp

    parts = (matrix.values().numpy(), matrix.col_indices().numpy(), matrix.crow_indices().numpy())
    return sp.csr_matrix(parts, shape=tuple(matrix.shape))


def _plain_objective(problem, posterior):
    """The MAP-B-G objective and gradient in NumPy/SciPy: (fun(w) -> (−log posterior, −grad), counters)."""
    import numpy as np
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    import torch

    mdp = problem.mdp
    S, A, gamma = mdp.num_states, mdp.num_actions, mdp.discount
    t = mdp.transition_matrix  # (A·S, S) CSR, row a·S + s
    T = _scipy_csr(t)
    phi = _scipy_csr(mdp.features) if mdp.features.layout == torch.sparse_csr else mdp.features.numpy()
    counts = posterior.likelihood.counts.numpy()  # (S, A) demonstrated pairs
    visits = counts.sum(axis=1)
    prior = posterior.prior
    loc, scale = prior.loc.numpy(), prior.scale.numpy()
    state = {"policy": np.zeros(S, dtype=np.int64), "evaluations": 0, "factorizations": 0}
    rows_of = np.arange(S)

    def fun(w):
        state["evaluations"] += 1
        r = phi @ w
        policy = state["policy"]
        while True:
            P = T[policy * S + rows_of]  # (S, S): T^π
            lu = sla.splu((sp.identity(S, format="csc") - gamma * P).tocsc())
            state["factorizations"] += 1
            v = lu.solve(r)
            q = r[:, None] + gamma * (T @ v).reshape(A, S).T
            best = q.max(axis=1)
            keep = q[rows_of, policy] >= best - 1e-9 * max(1.0, np.abs(best).max())
            improved = np.where(keep, policy, q.argmax(axis=1))
            if np.array_equal(improved, policy):
                break
            policy = improved
        state["policy"] = policy
        z = BETA * q
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        p /= p.sum(axis=1, keepdims=True)
        log_lik = float((counts * (z - np.log(np.exp(z).sum(axis=1, keepdims=True)))).sum())
        g_q = BETA * (counts - visits[:, None] * p)  # d log-lik / dQ, (S, A)
        # Q = r 1ᵀ + γ T v and v = (I − γT^π)⁻¹ r: the adjoint y solves (I − γT^π)ᵀ y = γ Tᵀ g_q
        g_v = gamma * (T.T @ g_q.T.reshape(-1))
        y = lu.solve(g_v, trans="T")
        g_r = g_q.sum(axis=1) + y
        log_prior = -0.5 * float((((w - loc) / scale) ** 2).sum())
        grad = phi.T @ g_r - (w - loc) / scale**2
        return -(log_lik + log_prior), -grad

    return fun, state


def measure_plain_scipy(size: int) -> dict:
    """The NumPy/SciPy reference to convergence from the same start, same box."""
    import numpy as np
    import scipy.optimize as so
    import torch

    problem, posterior = _problem(size)
    fun, state = _plain_objective(problem, posterior)
    w0 = posterior.reward_model.weight.detach().numpy().copy()
    low, high = (bound.expand(len(w0)).tolist() for bound in (posterior.prior.low, posterior.prior.high))
    bounds = list(zip(low, high, strict=True))
    fun(w0)  # warm-up: the first call pays for SciPy's lazy imports (not counted below)
    state["factorizations"] = state["evaluations"] = 0
    state["policy"][:] = 0
    start = time.perf_counter()
    found = so.minimize(fun, w0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": 500})
    seconds = time.perf_counter() - start
    with torch.no_grad():
        posterior.reward_model.weight.copy_(torch.from_numpy(found.x))
        ours_there = float(posterior())
    # same objective up to the prior's constant: compare differences between two points
    reference_there = -fun(found.x)[0]
    reference_start = -fun(w0)[0]
    with torch.no_grad():
        posterior.reward_model.weight.copy_(torch.from_numpy(w0))
        ours_start = float(posterior())
    agree = abs((ours_there - ours_start) - (reference_there - reference_start))
    if agree > 1e-6 * max(1.0, abs(ours_there - ours_start)):
        raise AssertionError(f"the scipy reference is not our objective: differences disagree by {agree}")
    return {
        "seconds": seconds,
        "steps": int(found.nit),
        "evaluations": int(found.nfev),
        "factorizations": state["factorizations"] - 2,  # the two checks above are not part of the fit
        "reference_evaluations_check": state["evaluations"] - 2 == found.nfev,
        "log_posterior": ours_there,
        "status": "converged" if found.success else str(found.message),
        "peak_gb": _peak_gb(),
        "weights_max_abs": float(np.abs(found.x).max()),
    }


def measure_solve_only(size: int) -> dict:
    """Building the MDP and one cold policy iteration (where a whole fit is out of reach)."""
    import torch

    import torch_mapirl as mi
    from torch_mapirl import envs

    torch.set_num_threads(1)
    start = time.perf_counter()
    mdp = envs.gridworld_mdp(size, BLOCK)
    build = time.perf_counter() - start
    weight = envs.sample_gridworld_weights(mdp.num_features, torch.Generator().manual_seed(0), std=1.0)
    start = time.perf_counter()
    result = mi.mdp.policy_iteration(mdp, mdp.linear_reward(weight))
    return {
        "build_seconds": build,
        "seconds": time.perf_counter() - start,
        "pi_iterations": result.iterations,
        "seconds_per_factorization": (time.perf_counter() - start) / result.iterations,
        "peak_gb": _peak_gb(),
    }


MEASURES = {
    "ours": measure_ours,
    "ours_no_presweeps": lambda size: measure_ours(size, presweeps=0),
    "scipy": measure_plain_scipy,
    "solve": measure_solve_only,
}


def _in_subprocess(kind: str, size: int, timeout: float) -> dict:
    command = [sys.executable, os.path.abspath(__file__), "--one", kind, str(size)]
    env = {**os.environ, "PYTHONPATH": os.path.dirname(HERE)}
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, check=True)
    except subprocess.TimeoutExpired:
        return {"skipped": f"did not finish in {timeout:.0f} s"}
    except subprocess.CalledProcessError as error:
        return {"failed": error.stderr.strip().splitlines()[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _imitation(size: int, block: int, python: str) -> dict:
    if not os.path.exists(python):
        return {"skipped": f"no imitation venv at {python}"}
    if size**4 * 4 * 8 > 8 * 2**30:
        return {"skipped": "its dense (S, A, S) transitions need more than 8 GB"}
    sys.path.insert(0, HERE)
    from maxent_vs_imitation import peer_ms

    from mapirl_paper import make_problem

    return {"ms_per_iteration": peer_ms(make_problem("gridworld", size=size, block=block, seed=0), python, 3)}


def _plot(rows: list[dict], path: str) -> None:
    try:
        import matplotlib
    except ImportError:
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["states"] == 16 * r["features"]]  # the 4×4-block series only
    fig, ax = plt.subplots(figsize=(6, 4))
    for kind, label in (("ours", "ours: fit_map"), ("scipy", "plain scipy: fit"), ("solve", "ours: one cold PI")):
        # a fit stopped by --fit-limit is no fit's cost: it gets its own marker
        done = [r for r in rows if "seconds" in r.get(kind, {}) and r[kind].get("status") != "TIMEOUT"]
        points = [(r["states"], r[kind]["seconds"]) for r in done]
        if points:
            ax.loglog(*zip(*points, strict=True), marker="o", label=label)
    stopped = [(r["states"], r["ours"]["seconds"]) for r in rows if r.get("ours", {}).get("status") == "TIMEOUT"]
    if stopped:
        label = "ours: stopped by --fit-limit"
        ax.loglog(*zip(*stopped, strict=True), marker="x", linestyle="none", color="C0", label=label)
    ax.set_xlabel("states")
    ax.set_ylabel("seconds")
    ax.set_title("MAP-B-G on the gridworld (4×4 blocks), 1 thread")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _table(rows: list[dict]) -> str:
    lines = [
        "| states | d | ours: s | evals | factorizations | peak GB | ours without presweeps: s (factorizations) "
        "| plain scipy: s | evals | factorizations | peak GB | ours / scipy | one cold PI: s (iterations) "
        "| imitation MCE IRL step (ms) |",
        "|" + "---|" * 14,
    ]

    def cell(record: dict, key: str, form: str) -> str:
        if key in record:
            return format(record[key], form)
        return record.get("skipped", record.get("failed", "–")) if key == "seconds" else "–"

    for r in rows:
        ours, ref, solve, peer = r.get("ours", {}), r.get("scipy", {}), r.get("solve", {}), r.get("imitation", {})
        stopped = ours.get("status") == "TIMEOUT"  # a time-limited fit: no fit's cost, no ratio
        ours_seconds = cell(ours, "seconds", ".2f")
        if stopped:
            ours_seconds = f"{ours['seconds']:.0f} (limit hit at step {ours['steps']})"
        finished = "seconds" in ours and "seconds" in ref and not stopped
        ratio = f"{ours['seconds'] / ref['seconds']:.2f}×" if finished else "–"
        pi = f"{solve['seconds']:.1f} ({solve['pi_iterations']})" if "seconds" in solve else "–"
        bare = r.get("ours_no_presweeps", {})
        no_sweeps = f"{bare['seconds']:.1f} ({bare['factorizations']})" if "seconds" in bare else "–"
        lines.append(
            f"| {r['states']} | {r['features']} | {ours_seconds} | {cell(ours, 'evaluations', 'd')} "
            f"| {cell(ours, 'factorizations', 'd')} | {cell(ours, 'peak_gb', '.2f')} | {no_sweeps} "
            f"| {cell(ref, 'seconds', '.2f')} "
            f"| {cell(ref, 'evaluations', 'd')} | {cell(ref, 'factorizations', 'd')} | {cell(ref, 'peak_gb', '.2f')} "
            f"| {ratio} | {pi} | {cell(peer, 'ms_per_iteration', '.1f')} |"
        )
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    """Measure every size, print the table, write the JSON and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[24, 32, 100], help="grid sides N (N² states)")
    parser.add_argument("--scipy-sizes", type=int, nargs="*", default=[24, 32, 100], help="where scipy runs")
    parser.add_argument("--solve-only", type=int, nargs="*", default=[], help="sides measured by one cold PI only")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per measurement")
    parser.add_argument("--block", type=int, default=4, help="feature block side M (d = (N/M)²)")
    parser.add_argument(
        "--fit-limit",
        type=float,
        help="seconds each fit of ours may run (fit_map's timeout_sec); the baselines are skipped",
    )
    parser.add_argument("--presweeps", type=int, help="OptimalQ's presweeps for our fits (default: auto)")
    parser.add_argument("--imitation-python", default=os.environ.get("IMITATION_PYTHON", "/tmp/imit/bin/python"))
    parser.add_argument("--out", default=os.path.join(HERE, "results"), help="folder of scale.json and scale.png")
    parser.add_argument("--one", nargs=2, metavar=("KIND", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(MEASURES[args.one[0]](int(args.one[1]))))
        return []
    os.environ["SCALE_BLOCK"] = str(args.block)
    os.environ["SCALE_FIT_LIMIT"] = "" if args.fit_limit is None else str(args.fit_limit)
    os.environ["SCALE_PRESWEEPS"] = "" if args.presweeps is None else str(args.presweeps)
    baselines = args.fit_limit is None  # a time-limited fit is measured alone
    rows = []
    for size in sorted(set(args.sizes) | set(args.solve_only)):
        row = {"states": size * size, "features": (size // args.block) ** 2}
        if size in args.sizes:
            row["ours"] = _in_subprocess("ours", size, args.timeout)
            if size * size >= 10_000 and baselines:  # presweeps="auto" turns them on: the fit without them
                row["ours_no_presweeps"] = _in_subprocess("ours_no_presweeps", size, args.timeout)
        if size in args.scipy_sizes and size in args.sizes and baselines:
            row["scipy"] = _in_subprocess("scipy", size, args.timeout)
        if size in args.solve_only or (size >= 100 and baselines):
            row["solve"] = _in_subprocess("solve", size, args.timeout)
        if size in args.sizes and baselines:  # last: it builds the peer's dense input in this process
            row["imitation"] = _imitation(size, args.block, args.imitation_python)
        rows.append(row)
        print(f"done {size}x{size}: {json.dumps(row)}", flush=True)
    print(_table(rows))
    os.makedirs(args.out, exist_ok=True)
    previous = {}
    path = os.path.join(args.out, "scale.json")
    if os.path.exists(path):  # keep sizes measured by earlier runs (e.g. --solve-only 1000)
        with open(path) as handle:
            previous = {(r["states"], r["features"]): r for r in json.load(handle)["rows"]}
    for r in rows:  # a row measured now replaces the same measurements, keeps the others
        key = (r["states"], r["features"])
        previous[key] = {**previous.get(key, {}), **r}
    merged = [previous[k] for k in sorted(previous)]
    meta = {"date": time.strftime("%Y-%m-%d"), "python": sys.version.split()[0], "threads": 1, "beta": BETA}
    with open(path + ".tmp", "w") as handle:
        json.dump({"meta": meta, "rows": merged}, handle, indent=1)
    os.replace(path + ".tmp", path)
    _plot(merged, os.path.join(args.out, "scale.png"))
    return merged


if __name__ == "__main__":
    main()
