"""Puts the repository root on the path, so that a script finds the paper's harness beside it.

``mapirl_paper`` (the reproductions) is not part of the installed library; it sits at the
repository root, next to ``scripts/``. Python puts only ``scripts/`` on the path of
``python scripts/<name>.py``, so each script imports this module first. ``PYTHONPATH`` carries
the root to the study's worker processes and Ray workers, which import the harness's task
functions by name.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
if ROOT not in os.environ.get("PYTHONPATH", "").split(os.pathsep):
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")]))
