"""The Table 2 --quick study and a user sweep: the processes backend against a two-node Ray cluster.

    python benchmarks/study_backends.py            # about 1 minute on 2 cores

The cluster is real and local: ``ray start --head --num-cpus 1`` and a second node process
``ray start --address … --num-cpus 1``; the studies join it with ``--address auto``. Both
backends get 2 CPUs. The script checks that the CSVs are byte-identical, prints the wall
times and their ratio (the overhead of Ray), and stops the cluster whatever happens. Results go
to ``benchmarks/results/study_backends.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PORT = 6391


def _timed(command: list[str], env: dict) -> float:
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def _ray(*args: str, env: dict) -> None:
    ray = os.path.join(os.path.dirname(sys.executable), "ray")
    subprocess.run([ray, *args], env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main(argv=None) -> dict:
    """Run both studies on both backends; returns the measurements."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results"), help="folder of the JSON")
    args = parser.parse_args(argv)
    work = tempfile.mkdtemp(prefix="study-backends-")
    env = {**os.environ, "PYTHONPATH": ROOT}
    python = sys.executable
    studies = {
        "table2_quick": lambda folder, extra: [
            python, "scripts/reproduce_table2.py", "--quick", "--no-progress",
            "--out", os.path.join(folder, "out"), "--runs", os.path.join(folder, "runs"), *extra,
        ],
        "user_sweep": lambda folder, extra: [
            python, "examples/ray_sweep.py", "--no-progress", "--out", os.path.join(folder, "sweep"), *extra,
        ],
    }  # fmt: skip
    seconds: dict = {}
    for name, command in studies.items():
        seconds[name] = {"processes": _timed(command(os.path.join(work, name, "processes"), ["--processes", "2"]), env)}
    _ray("start", "--head", "--num-cpus", "1", "--port", str(PORT), "--include-dashboard", "false", env=env)
    try:
        _ray("start", "--address", f"127.0.0.1:{PORT}", "--num-cpus", "1", env=env)
        cluster_env = {**env, "RAY_ADDRESS": f"127.0.0.1:{PORT}"}
        for name, command in studies.items():
            extra = ["--backend", "ray", "--address", "auto"]
            seconds[name]["ray_two_nodes"] = _timed(command(os.path.join(work, name, "ray"), extra), cluster_env)
    finally:
        _ray("stop", "--force", env=env)
    same = {}
    for name, table in (("table2_quick", "out/table2.csv"), ("user_sweep", "sweep/sweep.csv")):
        with (
            open(os.path.join(work, name, "processes", table), "rb") as a,
            open(os.path.join(work, name, "ray", table), "rb") as b,
        ):
            same[name] = a.read() == b.read()
    shutil.rmtree(work)
    record = {
        "seconds": seconds,
        "ray_over_processes": {name: s["ray_two_nodes"] / s["processes"] for name, s in seconds.items()},
        "identical_csv": same,
        "cpus": {"processes": 2, "ray": "2 nodes x 1 CPU"},
    }
    print(f"{'study':14} {'processes (s)':>14} {'2-node Ray (s)':>15} {'ratio':>6} identical CSV")
    for name, s in seconds.items():
        ratio = record["ray_over_processes"][name]
        print(f"{name:14} {s['processes']:14.1f} {s['ray_two_nodes']:15.1f} {ratio:6.2f} {same[name]}")
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "study_backends.json"), "w") as handle:
        json.dump(record, handle, indent=1)
    return record


if __name__ == "__main__":
    main()
