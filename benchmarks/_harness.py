"""Puts the repository root on the path for the benchmarks that reuse the paper's harness (see scripts/_harness.py)."""

import os
import runpy

runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "scripts", "_harness.py"))
