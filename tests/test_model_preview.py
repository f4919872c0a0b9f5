"""The model compensator's preview in O(modes) (design §12.2, ``compensation/preview.py``)
against the soil's own steps over the horizon: the same loop run with both gives the same
command to rounding."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from rtdst.config import paper_config, with_overrides
from rtdst.lab.factory import lab_from_config
from rtdst.realtime.compensation import CompensatorContext, ModelCompensator, register
from rtdst.realtime.compensation import model as slot
from rtdst.realtime.compensation.delay import GAIN_SLOT, adaptive_delay_update
from rtdst.realtime.compensation.disturbance import observer_predict, observer_step
from rtdst.realtime.compensation.drift import drift_step
from rtdst.realtime.compensation.interaction import (
    interaction_advance,
    interaction_begin,
    interaction_step,
)
from rtdst.realtime.compensation.polynomial import extrapolate_eval, polynomial_fit_matrix
from rtdst.realtime.compensation.preview import PreviewArrays, preview_advance, preview_output
from rtdst.realtime.compensation.servo import CORR, servo_correct, servo_update
from rtdst.realtime.inverse import filter_step
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.realtime.rocking import rocking_step
from rtdst.realtime.soil_step import SoilStateSpace
from rtdst.workflow import build, excitation_for

pytestmark = pytest.mark.usefixtures("private_cache")

REFERENCE = "model, soil stepped over the horizon (test)"


@functools.cache
def reference_kernel(soil_step):
    """The model compensator's kernel as it was before the preview: the soil stepped over
    the whole horizon from a copy of its state every step, O(modes × horizon). Its extra
    arrays (the soil's, a scratch state, two inputs and an output) follow the preview's."""

    @njit(nogil=True)
    def kernel(k, desired, achieved, sent, arrays):
        (diag, par, ug, g, state, u_now, lag, fit, hist, iphi, ig0, ig1, ic, idv, ist, gphi,
         gg0, gg1, gc, gdv, gst, est_par, est_state, cbuf, abuf, obs, ost, cmd, rsos, rstate,
         rscratch, csi, servo, drift, _preview, own) = arrays
        soil_arrays, scratch, ua, ub, y = own
        dt = par[slot._DT]
        p = int(par[slot._PLAT])
        kgrp = int(par[slot._KGRP])
        npl = lag.shape[0]
        last = ug.shape[0] - 1
        n_in = u_now.size
        nh = hist.shape[1]
        for c in range(n_in - kgrp):
            for i in range(nh - 1, 0, -1):
                hist[c, i] = hist[c, i - 1]
            hist[c, 0] = u_now[kgrp + c]
        if k == 0:
            diag[slot._D_DELAY] = par[slot._HORIZON]
            diag[slot._D_GAIN] = 1.0
        elif par[slot._ADAPT] != 0.0:
            diag[slot._D_DELAY] = adaptive_delay_update(est_par, est_state, cbuf, abuf,
                                                   diag[slot._D_INPUT], achieved)
            target = min(max(est_state[GAIN_SLOT], par[slot._GMIN]), par[slot._GMAX])
            diag[slot._D_GAIN] += par[slot._GRATE] * (target - diag[slot._D_GAIN])
            servo_update(servo, est_par, est_state, cbuf, achieved, diag[slot._D_DELAY])
        ahead = 1.0 + diag[slot._D_DELAY] / dt
        steps = max(1, math.ceil(ahead))
        for i in range(state.size):
            scratch[i] = state[i]
        for j in range(n_in):
            ua[j] = u_now[j]
        for i in range(rstate.shape[0]):
            rscratch[i, 0] = rstate[i, 0]
            rscratch[i, 1] = rstate[i, 1]
        before = ug[k, p] + lag[p, 0] + cmd[3]
        value = before
        low = drift_step(drift, before, achieved, k == 0)
        pull = 0.0
        if par[slot._CSI] != 0.0:
            pull = interaction_step(csi, achieved, k == 0)
            interaction_begin(csi)
        pull_now = pull
        pull_before = pull
        for s in range(1, steps + 1):
            kk = min(k + s, last)
            for j in range(kgrp):
                ub[j] = g[kk, j]
            for c in range(n_in - kgrp):
                ub[kgrp + c] = extrapolate_eval(fit, hist[c], float(s))
            soil_step(*soil_arrays, scratch, ua, ub, y)
            for j in range(n_in):
                ua[j] = ub[j]
            before = value
            value = ug[kk, p] + y[2 * npl + 2 * p] + rocking_step(rsos, rscratch,
                                                                   y[2 * npl + 2 * p + 1])
            if par[slot._CSI] != 0.0:
                pull_before = pull
                pull = interaction_advance(csi, value)
        frac = ahead - (steps - 1)
        predicted = before + frac * (value - before)
        diag[slot._D_INPUT] = predicted / diag[slot._D_GAIN]
        full = filter_step(iphi, ig0, ig1, ic, idv, ist, predicted, k == 0)
        plain = filter_step(gphi, gg0, gg1, gc, gdv, gst, predicted, k == 0)
        command = full + (1.0 / diag[slot._D_GAIN] - 1.0) * plain
        correction = pull_before + frac * (pull - pull_before) - low
        if par[slot._OBS] != 0.0:
            observer_step(obs, sent - servo[1][CORR], achieved - pull_now,
                          (diag[slot._D_DELAY] - par[slot._TAUF]) / dt, diag[slot._D_GAIN], k == 0)
            correction += observer_predict(obs, ahead)
        if par[slot._OBS] != 0.0 or par[slot._CSI] != 0.0 or drift[0][0] != 0.0:
            command -= filter_step(gphi, gg0, gg1, gc, gdv, ost, correction, k == 0)
        command += servo_correct(servo, diag[slot._D_INPUT] - correction, k == 0)
        return command

    return kernel


@register(REFERENCE)
class _Reference(ModelCompensator):
    """The model compensator with the reference kernel (and its arrays)."""

    def __init__(self, context: CompensatorContext) -> None:
        super().__init__(context)
        soil = context.soil
        self.arrays = (*self.arrays, (soil.arrays, soil.new_state(), np.zeros(soil.n_in),
                                      np.zeros(soil.n_in), np.zeros(soil.n_out)))
        self.kernel = reference_kernel(soil.kernels.step)


def padded(model, m: int):
    """``model`` with its soil padded to ``m`` modes: higher ones (to 20× its highest
    frequency, 5 % damping), coupled to the load groups and platforms by 1 % of its own."""
    soil = model.soil
    m0 = soil.size
    rng = np.random.default_rng(1)
    omega = np.concatenate([np.sqrt(np.diag(soil.stiffness)),
                            np.geomspace(1.05, 20.0, m - m0) * np.sqrt(soil.stiffness.max())])
    damping = np.zeros((m, m))
    damping[:m0, :m0] = soil.damping
    damping[m0:, m0:] = np.diag(0.1 * omega[m0:])
    scale = max(np.abs(t).max() for t in soil.readout.values())
    readout = {p: np.hstack([t, 0.01 * scale * rng.standard_normal((2, m - m0))])
               for p, t in soil.readout.items()}
    load = np.vstack([soil.load, 0.01 * np.abs(soil.load).max()
                      * rng.standard_normal((m - m0, soil.load.shape[1]))])
    soil = replace(soil, mass=np.eye(m), damping=damping, stiffness=np.diag(omega**2),
                   readout=readout, load=load, info={**soil.info, "modes": m})
    coupling = {b.name: np.column_stack([np.ones(b.n), b.heights]) @ readout[b.platform]
                for b in model.buildings}
    return replace(model, soil=soil, coupling=coupling)


def _run(model, exc, method: str) -> PartitionedTest:
    cfg = model.config
    tc = cfg.test
    physical = next(b for b in model.buildings if b.role == "physical")
    test = PartitionedTest(model, exc, lab_from_config(cfg, physical), coupling=tc.coupling,
                           compensation=tc.compensation.model_copy(update={"method": method}),
                           table_model=tc.table_model,
                           rocking=(tc.rocking_equivalence, tc.rocking_damping_floor))
    test.open()
    for k in range(test.n_steps):
        test.step(k)
    test.close()
    return test


@pytest.mark.parametrize(("overrides", "modes"), [
    # the paper's system (default configuration, its reduction) at 0.3 g: S1 and S2 yield
    ({"ground_motion.pga_g": 0.3, "ground_motion.duration": 6.0}, None),
    # a 250-mode soil (the small mesh's padded), 0.4 g
    ({"soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 3.0,
      "ground_motion.pga_g": 0.4, "reduction.criterion": "participation"}, 250),
])
def test_preview_gives_the_command_of_the_soil_stepped_over_the_horizon(overrides, modes):
    """The loop with the preview and with the soil stepped over the horizon from its state
    every step (``reference_kernel``, the method before) sends the same command to 1e-12 of
    its scale, while the delay estimate moves the horizon over several step counts and the
    buildings yield."""
    model = build(with_overrides(paper_config(), {"test.compensation.method": "model",
                                                  **overrides}))
    if modes is not None:
        model = padded(model, modes)
    exc = excitation_for(model)
    new, old = _run(model, exc, "model"), _run(model, exc, REFERENCE)
    assert new.compensator.preview.window.shape[0] > 2
    sent = new.rec[:, new.cols.fixed("sent")]
    scale = np.abs(sent).max()
    assert scale > 1.0  # m/s²: the record is on
    np.testing.assert_allclose(sent, old.rec[:, old.cols.fixed("sent")], rtol=0,
                               atol=1e-12 * scale)
    delay = new.rec[:, new.cols.fixed("delay")]
    steps = np.ceil(1.0 + delay / model.dt)
    assert np.unique(steps).size >= 2  # the horizon's step count changes
    shear = np.abs(new.rec[:, new.cols.block("num_shear")]).max(axis=0)
    fy = np.concatenate([b.fy for b in model.buildings if b.role == "numerical"])
    assert np.any(shear > fy)  # S2 past its yield force (hardening ratio 0.01)


@pytest.mark.parametrize("method", ["modal", "dense"])
def test_preview_window_is_the_soil_stepped_from_its_state(method):
    """At every step of a random 8-mode soil with one load group and two extrapolated inputs
    (quadratic through 6 samples), each of the window's 12 outputs ahead equals the soil's
    own steps from a copy of its state to 1e-12 of their scale, for the modal and the dense
    kernels (the far end read through ``C Φ^W`` in each one's state layout)."""
    rng = np.random.default_rng(3)
    m, n_steps, window = 8, 200, 12
    omega = np.linspace(5.0, 80.0, m)
    soil = SoilStateSpace(np.diag(omega**2), np.diag(0.1 * omega), rng.standard_normal((m, 3)),
                          1.0 / 1024.0, out_pos=rng.standard_normal((2, m)),
                          out_acc=rng.standard_normal((2, m)), method=method)
    rows = (2, 3)
    g = np.ascontiguousarray(rng.standard_normal((n_steps, 1)))
    fit = polynomial_fit_matrix(2, 6)
    hist = np.zeros((2, 6))
    state = soil.new_state()
    pv = PreviewArrays.design(soil, rows, window, 1, fit.shape[0], state)
    u_prev, u_now, y = np.zeros(3), np.zeros(3), np.zeros(4)
    worst, scale = 0.0, 0.0
    for k in range(n_steps):
        u_now[:] = [g[k, 0], *np.sin(0.05 * k + np.array([0.0, 1.0])) + 0.1 * rng.random(2)]
        if k > 0:
            soil.step(state, u_prev, u_now, y)
        hist[:, 1:] = hist[:, :-1].copy()
        hist[:, 0] = u_now[1:]
        preview_advance(pv, k, state, u_now, g, fit, hist)
        x, ua = state.copy(), u_now.copy()
        for s in range(1, window + 1):
            ub = np.array([g[min(k + s, n_steps - 1), 0],
                           *(extrapolate_eval(fit, hist[c], float(s)) for c in range(2))])
            soil.step(x, ua, ub, y)
            ua = ub
            got = np.array(preview_output(pv, s))
            worst = max(worst, float(np.abs(got - y[list(rows)]).max()))
            scale = max(scale, float(np.abs(y[list(rows)]).max()))
        u_prev[:] = u_now
    assert scale > 1.0
    assert worst <= 1e-12 * scale, (worst, scale)
