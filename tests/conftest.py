"""Shared fixtures: float64 by default, seeded generators, random MDPs (dense and sparse)."""

from __future__ import annotations

import pathlib
import sys

import pytest
import torch

from tests.helpers import random_mdp

torch.set_default_dtype(torch.float64)

# tests load scripts in-process; their first import, `_harness`, lives in scripts/
SCRIPTS = str(pathlib.Path(__file__).resolve().parents[1] / "scripts")
if SCRIPTS not in sys.path:
    sys.path.append(SCRIPTS)


@pytest.fixture
def generator() -> torch.Generator:
    """A fresh CPU generator with a fixed seed."""
    return torch.Generator().manual_seed(1234)


@pytest.fixture
def small_mdp(generator):
    return random_mdp(6, 3, discount=0.9, generator=generator, density=0.6)
