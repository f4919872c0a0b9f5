"""rtdst.realtime — per-step building blocks of the real-time test (design §2.5, §2.7).

- :mod:`~rtdst.realtime.soil_step` — exact state-space step of the reduced soil (Eq. 8),
  modal O(m) fast path and dense reference (:class:`SoilStateSpace`).
- :mod:`~rtdst.realtime.compensation` — delay compensation: polynomial extrapolation,
  adaptive delay estimation, offline cross-correlation delay.
- :mod:`~rtdst.realtime.executive` — the fixed-rate loop runner (:func:`run_realtime`).

:func:`warmup` compiles (or loads from numba's cache) every per-step kernel of this package
and of :mod:`rtdst.lab`, so that nothing is compiled once the clock runs.

Assembling the partitioned loop (paper §3.4 steps 1–4, design §2.5) from these blocks::

    ss = SoilStateSpace.for_branch(model.soil, platforms, dt)            # Eq. 8
    lab.open(LabSetup(dt, n_floors, n_steps, TableLimits(...)))
    ex, est = PolynomialExtrapolator(3, dt), AdaptiveDelayEstimator(dt, initial_delay=…)
    state, y = ss.new_state(), np.zeros(ss.n_out)       # u_prev, u_now: (n_in,) arrays
    lab.command(0, ü_g1(t_0))                           # the first command, before the clock

    def step(k):                                        # run_realtime(step, n, rate, ramp=…)
        m = lab.measure(); validate_measurement(m, k)   # S1 at t_k (after command k)
        a1 = m.floor_acceleration + h φ̈_c − r            # rocking correction, r = K[φ̈_c] (§2.7)
        …S2 Newmark–Newton step with ü_g2(t_k) + B_2 q̈_D…
        u_now[:] = [g(t_k), Σm a1, Σm h a1, Σm a2, Σm h a2]   # R_jᵀ M_j a_j per platform
        ss.step(state, u_prev, u_now, y)                # y = [u_c, φ_c …, ü_c, φ̈_c …] at t_k
        desired = ü_g1(t_{k+1}) + ü_c + r               # table command, one-step lag (paper)
        sent = ex(desired, est.delay)                   # delay compensation
        lab.command(k + 1, sent); est.update(sent, lab.measure().table_acceleration)
        u_prev[:] = u_now

For a lag-free (implicit) soil update, ``ss.propagate`` runs before the measurement arrives
and ``ss.complete`` after it: ``y_{k+1} = y_pre + E u_{k+1}`` is affine in the new input.
The ``stabilised`` coupling (:mod:`~rtdst.realtime.partitioned`) also solves a linear model of
S1 with the soil (``for_branch(…, building=AttachedBuilding(…))``) and feeds only the
measured accelerations less that model's under the commanded base.
The spectral radius of the coupled step needs the soil's discrete matrices:
``ss.discrete_matrices() → (Φ, Γ0, Γ1, C, D)``. Every kernel can also be called from an
``@njit`` loop (``ss.kernels.step(*ss.arrays, …)``, ``virtual_lab_step(*lab.kernel_args, a)``,
``extrapolate_push``, ``adaptive_delay_update``), e.g. for a fully compiled rehearsal.
"""

from rtdst.realtime.compensation import (
    AdaptiveDelayEstimator,
    PolynomialExtrapolator,
    estimate_delay_xcorr,
)
from rtdst.realtime.executive import OverrunPolicy, RampDown, RunOutcome, run_realtime
from rtdst.realtime.soil_step import SoilStateSpace


def warmup() -> None:
    """Compile every per-step kernel (soil dense and modal, compensation, virtual lab)."""
    import numpy as np

    from rtdst.lab.virtual import Specimen, VirtualLab

    k = np.diag([4.0, 9.0])
    c = np.array([[0.1, 0.01], [0.01, 0.2]])
    b = np.eye(2)
    for method in ("modal", "dense"):
        for hold in ("foh", "zoh"):
            SoilStateSpace(k, c, b, 1e-3, out_pos=b, out_acc=b, hold=hold,
                           method=method).warmup()
    PolynomialExtrapolator(3, 1e-3).warmup()
    AdaptiveDelayEstimator(1e-3, window=16, max_delay=0.01).warmup()
    spec = Specimen(np.ones(2), np.ones(2), np.full(2, np.inf), 0.01, 0.01 * np.eye(2))
    VirtualLab(spec).warmup()
    VirtualLab.ideal(spec).warmup()


__all__ = [
    "AdaptiveDelayEstimator",
    "OverrunPolicy",
    "PolynomialExtrapolator",
    "RampDown",
    "RunOutcome",
    "SoilStateSpace",
    "estimate_delay_xcorr",
    "run_realtime",
    "warmup",
]
