"""Reusable experiment drivers behind ``scripts/`` (layer 6: may use anything in the package)."""

from torch_mapirl.experiments.problems import (
    ALGORITHM_LETTERS,
    Problem,
    algorithm_name,
    build_posterior,
    make_problem,
)
from torch_mapirl.experiments.runs import RunDirectory

__all__ = ["Problem", "make_problem", "build_posterior", "algorithm_name", "ALGORITHM_LETTERS", "RunDirectory"]
