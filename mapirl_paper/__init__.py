"""The paper's reproductions, outside the installed library: the drivers behind ``scripts/``.

Figure 1 (`chain`), Table 2 (`table2`, `table2_study`), Figure 2 (`timing`), Tables 3–4
(`racetrack`), the posterior tables (`posterior`, `posterior_table`), the main job (`train`),
the real-data replications (`rust1987`, `sepsis`) and the paper's printed numbers (`paper`).
They use only ``torch_mapirl``'s public names and its study runner (``torch_mapirl.studies``);
``pip install torch_mapirl`` does not install them. The scripts find this package beside
``scripts/`` (see ``scripts/_harness.py``); from the repository root it imports as is.
"""

from mapirl_paper.problems import (
    ALGORITHM_LETTERS,
    Problem,
    algorithm_name,
    build_posterior,
    make_problem,
)

__all__ = ["Problem", "make_problem", "build_posterior", "algorithm_name", "ALGORITHM_LETTERS"]
