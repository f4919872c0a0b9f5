"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest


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


@pytest.fixture
def private_cache(tmp_path_factory: pytest.TempPathFactory,
                  monkeypatch: pytest.MonkeyPatch) -> Path:
    """A soil-reduction cache private to this test session (shared by its tests, so each
    reduction is computed once), never the user's."""
    path = tmp_path_factory.getbasetemp() / "cache"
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
