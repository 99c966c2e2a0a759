"""The product explains itself: no citations of internal documents, and math-page pointers resolve.

Users of the library have the repository, not the project's internal notes, so no file they
get may send them to those notes. Pointers of the form "docs/math.md, <Section>" must name a
``##`` or ``###`` heading of that page, so that renaming a section cannot leave them dangling.
"""

from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
MATH_PAGE = ROOT / "docs" / "math.md"

# What users get: the package, the scripts, the benchmarks, the docs, the examples, the README.
PRODUCT = ("torch_mapirl", "scripts", "benchmarks", "docs", "examples", "README.md")
EXCLUDED = {pathlib.Path(__file__).resolve(), (ROOT / "CHANGELOG.md").resolve()}
SKIPPED_DIRS = {"__pycache__", ".pytest_cache", ".hypothesis", ".ruff_cache"}

# Citations of the internal notes (built from parts so that this file does not cite them itself).
FORBIDDEN = [name + suffix for name in ("SPEC", "DESIGN") for suffix in (" §", ".md")] + ["../" + "shared"]

# "docs/math.md, <Section>": the section name runs to a closing parenthesis, a semicolon, a quote,
# a backtick, a sentence end or the end of the line.
POINTER = re.compile(r"docs/math\.md, (.+?)(?=\)|;|\"|`|\.\s|\.$|$)")


def _text_files(roots: tuple[str, ...]):
    """Every readable text file under ``roots`` (files or folders relative to the repository)."""
    for name in roots:
        root = ROOT / name
        paths = [root] if root.is_file() else sorted(root.rglob("*")) if root.is_dir() else []
        for path in paths:
            if not path.is_file() or path.resolve() in EXCLUDED:
                continue
            if SKIPPED_DIRS.intersection(path.relative_to(ROOT).parts):
                continue
            try:
                text = path.read_text(encoding="utf-8")
            except (UnicodeDecodeError, OSError):
                continue  # binary files (figures, checkpoints) cite nothing
            yield path.relative_to(ROOT).as_posix(), text


def _headings() -> set[str]:
    """The ``##`` and ``###`` headings of the math page, outside code fences."""
    headings, fenced = set(), False
    for line in MATH_PAGE.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and re.match(r"#{2,3} ", line):
            headings.add(line.lstrip("#").strip().rstrip("#").strip())
    return headings


def test_no_file_cites_internal_documents():
    found = [
        f"{path}:{number}: {line.strip()}"
        for path, text in _text_files(PRODUCT)
        for number, line in enumerate(text.splitlines(), 1)
        if any(pattern in line for pattern in FORBIDDEN)
    ]
    assert not found, "cite docs/math.md or the paper instead of internal documents:\n" + "\n".join(found)


def test_math_page_has_the_sections_others_link_to():
    headings = _headings()
    for section in (
        "Shapes and conventions",
        "Bellman equations and policy evaluation",
        "The optimality region test",
        "The adjoint gradient",
        "Likelihoods",
        "Priors",
        "Algorithm 1: the region cache",
        "Baselines",
        "Second order, Laplace and NUTS",
        "Ties, offsets and scales",
        "Experiment settings",
    ):
        assert section in headings, f"docs/math.md has no section {section!r}"


def test_math_page_pointers_name_existing_sections():
    headings = _headings()
    dangling, count = [], 0
    for path, text in _text_files((*PRODUCT, "tests")):
        for number, line in enumerate(text.splitlines(), 1):
            for match in POINTER.finditer(line):
                count += 1
                section = match.group(1).strip()
                if section not in headings:
                    dangling.append(f"{path}:{number}: {section!r}")
    assert count > 0, "no docs/math.md pointers found: is the pattern still right?"
    assert not dangling, f"pointers to sections docs/math.md does not have ({sorted(headings)}):\n" + "\n".join(
        dangling
    )
