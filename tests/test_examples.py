"""Every script in ``examples/`` runs (its quick case, ``RTDST_EXAMPLE_QUICK=1``) and the
public API's lazy names resolve."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import rtdst

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.py"))

pytestmark = pytest.mark.usefixtures("private_cache")


def test_there_are_examples():
    assert len(EXAMPLES) >= 4, EXAMPLES


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(script: Path, tmp_path: Path):
    """The example exits 0, prints its results and raises nothing; an output folder, where it
    takes one, is the test's own (the first argument)."""
    env = {**os.environ, "RTDST_EXAMPLE_QUICK": "1", "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "out")], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert len(done.stdout.strip().splitlines()) >= 2, done.stdout
    docstring = script.read_text(encoding="utf-8").split('"""')[1]
    assert "RTDST_EXAMPLE_QUICK" in docstring  # says what its quick case is


def test_public_names_resolve():
    for name in rtdst.__all__:
        assert getattr(rtdst, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        rtdst.nosuch  # noqa: B018


def test_every_module_is_in_the_api_reference():
    """Each module of the package (command-line front ends aside) has a ``::: module``
    entry in ``docs/api/`` (the reference pages are built from these, design §10.6)."""
    root = Path(__file__).parent.parent
    listed = set()
    for page in (root / "docs" / "api").glob("*.md"):
        listed |= {line[4:].strip() for line in page.read_text().splitlines()
                   if line.startswith("::: ")}
    src = root / "src"
    modules = {".".join(p.relative_to(src).with_suffix("").parts)
               for p in (src / "rtdst").rglob("*.py") if p.name != "__init__.py"}
    cli = {m for m in modules if m.startswith("rtdst.cli.") or m == "rtdst.__main__"}
    missing = sorted(modules - cli - listed)
    assert not missing, f"add to docs/api/*.md: {missing}"
