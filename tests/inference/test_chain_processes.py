"""Parallel chains end with their driver: a ``kill -9`` of the sampler leaves no process computing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from tests.studies.test_study_faults import _alive, _descendants, _wait_for

_SAMPLER = textwrap.dedent(
    """
    import torch
    import torch_mapirl as mi
    from tests.helpers import gridworld_problem

    mdp, _, _, _, demos = gridworld_problem(4, 2, trajectories=3, horizon=10)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 0.5), mi.BoltzmannLikelihood(mdp, demos))
    mi.sample_posterior(posterior, 100000, warmup_steps=100000, num_chains=2, processes=2, generator=0, warn=False)
    """
)


@pytest.mark.slow
def test_killing_the_sampler_ends_its_chain_processes(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    driver = subprocess.Popen(
        [sys.executable, "-c", _SAMPLER], cwd=root, env={**os.environ, "PYTHONPATH": root}, start_new_session=True
    )
    try:
        # two chain processes and Python's resource tracker, all started by the driver
        _wait_for(lambda: len(_descendants(driver.pid)) >= 3, 120, "the chain processes to start")
        workers = _descendants(driver.pid)
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        _wait_for(lambda: not any(_alive(pid) for pid in workers), 15, f"chain processes {sorted(workers)} to exit")
    finally:
        try:
            os.killpg(driver.pid, signal.SIGKILL)  # what this test started, should it fail midway
        except ProcessLookupError:
            pass
