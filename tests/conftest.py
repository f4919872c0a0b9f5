"""Shared fixtures of the test suite.

The whole session — every pytest-xdist worker and every process a test starts (the command
line, dask workers, examples) — shares one soil-reduction cache (``RTDST_CACHE_DIR``), made
before the workers start and removed at the end: each reduction is computed once per session,
and the user's own cache is never read or written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

_SESSION_CACHE = "RTDST_TEST_SESSION_CACHE"
_made = pytest.StashKey[str]()


def pytest_configure(config: pytest.Config) -> None:
    """On the controlling process (not an xdist worker: workers inherit the environment).
    Also a wide console (``COLUMNS``) for every process, so that no assertion on the command
    line's output depends on the terminal, or lack of one, that rich finds."""
    if os.environ.get("PYTEST_XDIST_WORKER") or os.environ.get(_SESSION_CACHE):
        return
    os.environ["COLUMNS"] = "200"
    path = tempfile.mkdtemp(prefix="rtdst-test-cache-")
    os.environ[_SESSION_CACHE] = os.environ["RTDST_CACHE_DIR"] = path
    config.stash[_made] = path


def pytest_unconfigure(config: pytest.Config) -> None:
    path = config.stash.get(_made, None)
    if path is not None:
        shutil.rmtree(path, ignore_errors=True)
        os.environ.pop(_SESSION_CACHE, None)


def opensees():
    """``openseespy.opensees``, or skip the test: openseespy is not installed, or it is but
    raises ``RuntimeError`` at import because Debian's ``libblas3``/``liblapack3`` are missing
    (``scripts/test.sh`` installs them when run as root)."""
    try:
        import openseespy.opensees as ops
    except (ImportError, RuntimeError, OSError) as exc:
        pytest.skip(f"openseespy unavailable ({exc}); it needs libblas3 liblapack3",
                    allow_module_level=True)
    return ops


def session_cache() -> Path:
    """The soil-reduction cache of this test session (module docstring)."""
    return Path(os.environ[_SESSION_CACHE])


@pytest.fixture
def private_cache(monkeypatch: pytest.MonkeyPatch) -> Path:
    """``RTDST_CACHE_DIR`` set to the session's cache (shared by every test and process of
    the session, so each reduction is computed once), never the user's."""
    path = session_cache()
    monkeypatch.setenv("RTDST_CACHE_DIR", str(path))
    return path


def loop_allocations(test, steps: tuple[int, ...]) -> list[int]:
    """numba's allocation count of an opened ``PartitionedTest``'s compiled loop step over
    each number of ``steps``, driven from a compiled loop (no Python boundary counted)."""
    import numpy as np
    from numba import njit
    from numba.core.runtime import _nrt_python as nrt
    from numba.core.runtime import rtsys

    @njit
    def drive(kernel, n, meas, frame):
        status = 0
        for k in range(n):
            status += kernel(k, meas, frame)
        return status

    if not nrt.memsys_stats_enabled():
        nrt.memsys_enable_stats()
    meas = np.zeros(2 * test.physical.n + 3)
    drive(test._kernel, 2, meas, test._frame)
    counts = []
    for n in steps:
        before = rtsys.get_allocation_stats().alloc
        assert drive(test._kernel, n, meas, test._frame) == 0
        counts.append(rtsys.get_allocation_stats().alloc - before)
    return counts
