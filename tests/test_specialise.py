"""Kernels specialised on other kernels and cached on disk (design §10.3,
``rtdst.realtime.specialise``): a fresh process loads the loop's kernels from numba's cache;
a kernel no file can import is still used, compiled in the process, with one note."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from rtdst.config import paper_config, with_overrides
from rtdst.config.schema import Compensation
from rtdst.lab import VirtualLab
from rtdst.lab.factory import specimen_for
from rtdst.realtime.compensation import Compensator, CompensatorContext, register
from rtdst.realtime.specialise import kernel_dir, specialise
from rtdst.workflow import build, excitation_for

pytestmark = pytest.mark.usefixtures("private_cache")

# the model compensator on a known table (tests/test_model_compensation.py), 1 s of record
CASE = {"soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 1.0,
        "reduction.criterion": "participation", "test.compensation.method": "model",
        "test.table_model": {"delay": 0.010, "poles": [[20.0, 0.7]]}}

# a fresh process: the same test opened, the compiled kernels' cache statistics printed
_FRESH = r"""
import json, sys
from rtdst.config import paper_config, with_overrides
from rtdst.lab import lab_from_config
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.workflow import build, excitation_for

cfg = with_overrides(paper_config(), json.loads(sys.argv[1]))
model = build(cfg)
lab = lab_from_config(cfg, model.building("S1"))
test = PartitionedTest(model, excitation_for(model), lab, compensation=cfg.test.compensation,
                       table_model=cfg.test.table_model)
test.open()
test.step(0)
test.close()
print(json.dumps({name: [sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()),
                         k.py_func.__module__]
                  for name, k in (("loop", test._kernel), ("model", test.compensator.kernel))}))
"""


def _fresh_process() -> dict[str, list]:
    out = subprocess.run([sys.executable, "-c", _FRESH, json.dumps(CASE)], capture_output=True,
                         text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_fresh_process_loads_the_loop_and_model_kernels_from_the_cache():
    """The first process compiles the specialised kernels (or loads them, if any process did
    before) and leaves them in numba's cache; a second fresh process compiles neither: the
    loop kernel is one cache hit and no miss, the model compensator's kernel, inside it, is
    not even loaded (no miss either). The loop's is a module of the kernel directory built on
    the model kernel itself (one for every soil: the preview holds what depends on it)."""
    _fresh_process()
    second = _fresh_process()
    assert second["loop"][:2] == [1, 0] and second["model"][:2] == [0, 0], second
    module = "rtdst.realtime.compensation.model"
    assert second["model"][2] == module
    loop = kernel_dir() / f"{second['loop'][2]}.py"
    assert f"from {module} import model_kernel as compensate" in loop.read_text()


# --------------------------------------------------------------------------- a small template
@njit(cache=True)
def _double(x):
    return 2.0 * x


@njit(cache=True)
def _negate(x):
    return -x


transform = _double  # the template's placeholder


@njit(cache=True)
def _twice_plus_one(x):
    """The template: ``transform`` twice, plus one."""
    return transform(transform(x)) + 1.0


def test_a_specialisation_binds_the_placeholder_and_is_written_once(caplog):
    """Each kernel gives its own module in the kernel directory, the same one on a second
    request (nothing rewritten, the fixed stamp kept); nothing is logged."""
    with caplog.at_level(logging.WARNING, "rtdst.realtime.specialise"):
        neg = specialise(_twice_plus_one, transform=_negate)
        dbl = specialise(_twice_plus_one, transform=_double)
    assert neg(3.0) == 4.0 and dbl(3.0) == 13.0
    assert specialise(_twice_plus_one, transform=_negate) is neg
    path = Path(sys.modules[neg.py_func.__module__].__file__)
    assert path.parent == kernel_dir() and neg.py_func.__module__ != dbl.py_func.__module__
    assert "from test_specialise import _negate as transform" in path.read_text()
    assert path.stat().st_mtime == 1_000_000_000
    assert not caplog.records


def test_an_unimportable_kernel_is_compiled_uncached_with_one_note(caplog):
    """A closure cannot be named by a file: the template runs with it bound, uncached
    (numba has no cache for it), and the note says which kernel and why, once."""
    offset = 10.0

    @njit
    def shifted(x):
        return x + offset

    with caplog.at_level(logging.WARNING, "rtdst.realtime.specialise"):
        kern = specialise(_twice_plus_one, transform=shifted)
        assert specialise(_twice_plus_one, transform=shifted) is kern
    assert kern(1.0) == 22.0
    assert kern.stats.cache_path is None  # numba keeps no cache for it
    assert len(caplog.records) == 1
    note = caplog.records[0].getMessage()
    assert "not cached" in note and "shifted" in note and "module's top level" in note


def test_a_name_that_is_no_placeholder_is_refused():
    with pytest.raises(ValueError, match="has no placeholder nothing_here"):
        specialise(_twice_plus_one, nothing_here=_double)


# --------------------------------------------------------------------------- the loop, both ways
@njit(cache=False, nogil=True)
def _half_kernel(k, desired, achieved, sent, arrays):
    """Test compensator: half the desired command."""
    return 0.5 * desired


def _half_closure():
    @njit(nogil=True)
    def half(k, desired, achieved, sent, arrays):
        return 0.5 * desired

    return half


@register("half (specialise test)")
class _Half(Compensator):
    def __init__(self, context: CompensatorContext) -> None:
        self.arrays = (np.array([0.0, 1.0]),)
        self.kernel = _half_kernel


@register("half closure (specialise test)")
class _HalfClosure(_Half):
    def __init__(self, context: CompensatorContext) -> None:
        super().__init__(context)
        self.kernel = _half_closure()


def test_a_closure_compensator_runs_the_loop_as_a_module_level_one(caplog):
    """The compensator seam keeps working for a kernel defined in a function: the loop kernel
    is compiled in the process (one note) and records exactly what the same kernel at a
    module's top level (specialised, cached) records."""
    from rtdst.realtime.partitioned import PartitionedTest

    cfg = with_overrides(paper_config(), {**CASE, "test.lab": "ideal"})
    model = build(cfg)
    exc = excitation_for(model)
    recs = []
    with caplog.at_level(logging.WARNING, "rtdst.realtime.specialise"):
        for method in ("half (specialise test)", "half closure (specialise test)"):
            lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")))
            test = PartitionedTest(model, exc, lab, compensation=Compensation(method=method))
            test.open()
            for k in range(test.n_steps):
                test.step(k)
            test.close()
            recs.append(test.rec)
    np.testing.assert_array_equal(recs[0], recs[1])
    assert [r.getMessage().split(" ")[0] for r in caplog.records] == ["loop_step"]
