"""State-space soil step (design §2.5, paper Eq. 8): exactness, modal vs dense, no allocation."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy import signal

from rtdst.realtime.soil_step import AttachedBuilding, SoilStateSpace
from rtdst.solvers.discrete import discretize

DT = 1.0 / 1024.0


def _system(m: int = 5, n_in: int = 2, seed: int = 0):
    rng = np.random.default_rng(seed)
    omega = np.linspace(6.0, 80.0, m)
    k = np.diag(omega**2)
    r = rng.normal(size=(m, m))
    c = 0.05 * (r @ r.T) + np.diag(2 * 0.05 * omega)  # full, positive definite
    b = rng.normal(size=(m, n_in))
    t = rng.normal(size=(2, m))
    return k, c, b, t


def _inputs(n: int, n_in: int) -> np.ndarray:
    t = np.arange(n) * DT
    cols = [np.sin(2 * np.pi * (2.0 + 3.0 * j) * t) + 0.4 * np.cos(2 * np.pi * 17.0 * t) * t
            for j in range(n_in)]
    return np.column_stack(cols)


@pytest.mark.parametrize("method", ["modal", "dense"])
@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_matches_scipy_lsim_full_damping(method: str, hold: str) -> None:
    k, c, b, t = _system()
    ss = SoilStateSpace(k, c, b, DT, out_pos=t, out_vel=t, out_acc=t, hold=hold,
                        method=method)
    assert ss.method == method
    u = _inputs(1500, 2)
    y = ss.simulate(u)
    time = np.arange(u.shape[0]) * DT
    _, y_ref, _ = signal.lsim(signal.StateSpace(ss.A, ss.B, ss.C, ss.D), u, time,
                              interp=(hold == "foh"))
    scale = np.abs(y_ref).max(axis=0)
    assert np.max(np.abs(y - y_ref) / scale) < 1e-9


def test_matches_fine_newmark_with_added_mass() -> None:
    """Non-identity mass (stabilised coupling's ``I + Σ BᵀMB``) vs a fine-step Newmark."""
    k, c, b, t = _system(m=3, n_in=1, seed=3)
    rng = np.random.default_rng(4)
    r = rng.normal(size=(3, 3))
    mass = np.eye(3) + 0.3 * r @ r.T
    ss = SoilStateSpace(k, c, b, DT, M_star=mass, out_pos=t, hold="foh")
    n = 400
    u = _inputs(n, 1)
    y = ss.simulate(u)
    # Newmark average acceleration with 64 sub-steps per step, linear input in between
    sub = 64
    h = DT / sub
    q = np.zeros(3)
    v = np.zeros(3)
    a = np.linalg.solve(mass, b @ u[0])
    keff = 4 / h**2 * mass + 2 / h * c + k
    y_ref = [t @ q]
    for i in range(n - 1):
        for s in range(1, sub + 1):
            us = u[i] + (u[i + 1] - u[i]) * s / sub
            rhs = b @ us + mass @ (4 / h**2 * q + 4 / h * v + a) + c @ (2 / h * q + v)
            qn = np.linalg.solve(keff, rhs)
            an = 4 / h**2 * (qn - q) - 4 / h * v - a
            v = v + h / 2 * (a + an)
            q, a = qn, an
        y_ref.append(t @ q)
    y_ref = np.array(y_ref)
    assert np.max(np.abs(y - y_ref)) / np.abs(y_ref).max() < 1e-5


@pytest.mark.parametrize("method", ["modal", "dense"])
def test_free_vibration_sdof_closed_form(method: str) -> None:
    omega, zeta = 2 * np.pi * 3.0, 0.05
    ss = SoilStateSpace([[omega**2]], [[2 * zeta * omega]], [[1.0]], DT, out_pos=[[1.0]],
                        out_vel=[[1.0]], method=method)
    q0, v0 = 0.01, -0.2
    y = ss.simulate(np.zeros((3000, 1)), q0=np.array([q0]), v0=np.array([v0]))
    t = np.arange(3000) * DT
    wd = omega * np.sqrt(1 - zeta**2)
    q = np.exp(-zeta * omega * t) * (q0 * np.cos(wd * t)
                                     + (v0 + zeta * omega * q0) / wd * np.sin(wd * t))
    assert np.max(np.abs(y[:, 0] - q)) < 1e-12
    # the state round trip is exact
    st = ss.new_state(np.array([q0]), np.array([v0]))
    qq, vv = ss.physical(st)
    assert qq[0] == pytest.approx(q0, abs=1e-15) and vv[0] == pytest.approx(v0, abs=1e-15)


@pytest.mark.parametrize("method", ["modal", "dense"])
def test_foh_exact_for_linear_ramp(method: str) -> None:
    """q̈ + c q̇ + k q = a0 + a1 t from rest: FOH reproduces the closed form at every step."""
    k, c = 40.0**2, 2 * 0.1 * 40.0
    a0, a1 = 0.3, 2.0
    ss = SoilStateSpace([[k]], [[c]], [[1.0]], DT, out_pos=[[1.0]], out_acc=[[1.0]],
                        hold="foh", method=method)
    t = np.arange(2000) * DT
    y = ss.simulate((a0 + a1 * t)[:, None])
    # particular q_p = (a0 + a1 t)/k − c a1/k², homogeneous part from q(0) = q̇(0) = 0
    qp0 = a0 / k - c * a1 / k**2
    vp0 = a1 / k
    wn = np.sqrt(k)
    zeta = c / (2 * wn)
    wd = wn * np.sqrt(1 - zeta**2)
    x0, v0 = -qp0, -vp0
    qh = np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + (v0 + zeta * wn * x0) / wd
                                   * np.sin(wd * t))
    q = (a0 + a1 * t) / k - c * a1 / k**2 + qh
    assert np.max(np.abs(y[:, 0] - q)) / np.abs(q).max() < 1e-11
    # ZOH is only first-order accurate on the same input
    zoh = SoilStateSpace([[k]], [[c]], [[1.0]], DT, out_pos=[[1.0]], hold="zoh",
                         method=method).simulate((a0 + a1 * t)[:, None])
    assert np.max(np.abs(zoh[:, 0] - q)) / np.abs(q).max() > 1e-4


def test_split_step_equals_step_and_feedthrough() -> None:
    k, c, b, t = _system(m=6, n_in=3, seed=1)
    u = _inputs(50, 3)
    for method in ("modal", "dense"):
        ss = SoilStateSpace(k, c, b, DT, out_pos=t, out_acc=t, method=method)
        s1 = ss.new_state()
        s2 = ss.new_state()
        y1 = np.zeros(ss.n_out)
        y2 = np.zeros(ss.n_out)
        yp = np.zeros(ss.n_out)
        for i in range(49):
            ss.step(s1, u[i], u[i + 1], y1)
            ss.propagate(s2, u[i], yp)
            # y_{k+1} is affine in u_{k+1} with slope E
            np.testing.assert_allclose(yp + ss.E @ u[i + 1], y1, rtol=1e-12, atol=1e-14)
            ss.complete(s2, u[i + 1], yp, y2)
            np.testing.assert_allclose(y2, y1, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(s1, s2, rtol=1e-12, atol=1e-15)
        yo = np.zeros(ss.n_out)
        ss.output(s1, u[49], yo)
        np.testing.assert_allclose(yo, y1, rtol=1e-12, atol=1e-14)


def test_modal_and_dense_agree_and_discrete_matrices() -> None:
    k, c, b, t = _system(m=8, n_in=2, seed=2)
    modal = SoilStateSpace(k, c, b, DT, out_pos=t, out_acc=t)
    dense = SoilStateSpace(k, c, b, DT, out_pos=t, out_acc=t, method="dense")
    assert modal.method == "modal" and modal.cond < 1e3
    u = _inputs(800, 2)
    np.testing.assert_allclose(modal.simulate(u), dense.simulate(u), rtol=0, atol=1e-10
                               * np.abs(dense.simulate(u)).max())
    for a_m, a_d in zip(modal.discrete_matrices(), dense.discrete_matrices(), strict=True):
        np.testing.assert_allclose(a_m, a_d, atol=1e-12)
    np.testing.assert_allclose(modal.E, dense.E, rtol=1e-9, atol=1e-12)


def test_overdamped_modes_stay_real() -> None:
    """Real eigenvalues (overdamped, e.g. strong dashpots) are kept as real coordinates."""
    k = np.diag([4.0, 100.0, 900.0])
    c = np.diag([10.0, 1.0, 100.0])  # modes 1 and 3 overdamped
    b = np.ones((3, 1))
    ss = SoilStateSpace(k, c, b, DT, out_pos=np.eye(3), out_vel=np.eye(3))
    assert ss.method == "modal" and ss.info["real_modes"] == 4
    dense = SoilStateSpace(k, c, b, DT, out_pos=np.eye(3), out_vel=np.eye(3), method="dense")
    u = _inputs(500, 1)
    np.testing.assert_allclose(ss.simulate(u), dense.simulate(u), atol=1e-13)


def test_defective_system_falls_back_to_dense() -> None:
    """A critically damped SDOF has a defective state matrix: auto → dense, modal → error."""
    k = 25.0
    c = 2 * np.sqrt(k)
    ss = SoilStateSpace([[k]], [[c]], [[1.0]], DT, out_pos=[[1.0]])
    assert ss.method == "dense" and "fallback" in ss.info
    with pytest.raises(ValueError, match="modal form rejected"):
        SoilStateSpace([[k]], [[c]], [[1.0]], DT, out_pos=[[1.0]], method="modal")


def test_discretize_against_scipy() -> None:
    k, c, b, t = _system(m=3, n_in=2)
    ss = SoilStateSpace(k, c, b, DT, out_pos=t, method="dense")
    phi, g0, g1 = discretize(ss.A, ss.B, DT, "zoh")
    ad, bd, *_ = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), DT, method="zoh")
    np.testing.assert_allclose(phi, ad, atol=1e-14)
    np.testing.assert_allclose(g0, bd, atol=1e-14)
    assert g1.shape == (6, 0)


def test_validation_messages() -> None:
    with pytest.raises(ValueError, match="must be"):
        SoilStateSpace(np.eye(2), np.eye(3), np.ones((2, 1)), DT)
    with pytest.raises(ValueError, match="hold"):
        SoilStateSpace(np.eye(2), np.eye(2), np.ones((2, 1)), DT, hold="tustin")
    with pytest.raises(ValueError, match="out_pos"):
        SoilStateSpace(np.eye(2), np.eye(2), np.ones((2, 1)), DT, out_pos=np.ones((1, 3)))


class _Soil:
    """A minimal stand-in of :class:`rtdst.branch.model.SoilModel` (reduced)."""

    def __init__(self, m: int) -> None:
        k, c, b, t = _system(m=m, n_in=2, seed=5)
        self.mass = np.eye(m)
        self.stiffness = k
        self.damping = c
        self.load = b
        self.readout = {"P1": t, "P2": 0.5 * t[::-1]}


def test_for_branch_layout() -> None:
    soil = _Soil(6)
    ss = SoilStateSpace.for_branch(soil, ["P1", "P2"], DT)
    assert ss.n_in == 2 + 4 and ss.n_out == 8
    assert ss.input_names == ["g0", "g1", "V[P1]", "Mot[P1]", "V[P2]", "Mot[P2]"]
    assert ss.output_names[:2] == ["u_c[P1]", "phi_c[P1]"]
    # a steady base shear on P1 holds the soil in its static shape K q = −T₁ᵀ [V, 0]
    u = np.zeros((500, 6))
    u[:, 2] = 1e3
    q_static = np.linalg.solve(soil.stiffness, -soil.readout["P1"].T @ np.array([1e3, 0.0]))
    y = ss.simulate(u, q0=q_static)
    np.testing.assert_allclose(y[:, :2], np.tile(soil.readout["P1"] @ q_static, (500, 1)),
                               rtol=1e-9)
    assert np.abs(y[:, 4:]).max() < 1e-9 * np.abs(y[:, :2]).max() * soil.stiffness.max()


def _attached(soil: _Soil, stiffness: float) -> AttachedBuilding:
    """A 3-storey shear building on P1 (masses 0.2, 0.2, 0.1 of the soil's unit modal
    masses, floors at 3, 6, 9 m), its storeys ``stiffness`` each, 2 % stiffness damping."""
    masses = np.array([0.2, 0.2, 0.1])
    k = stiffness * np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]])
    rigid = np.column_stack([np.ones(3), [3.0, 6.0, 9.0]])
    return AttachedBuilding("P1", rigid @ soil.readout["P1"], masses, 1e-4 * k, k)


def test_an_attached_rigid_building_is_its_added_mass() -> None:
    """The stabilised coupling's model of the physical building solved with the soil
    (design §2.4–2.5): its record enters after the load groups, and a building far stiffer
    than the soil moves with its platform, so the soil responds as with the rigid-body added
    mass ``Bᵀ M B`` on its left-hand side and the load ``−Bᵀ M 1 ü_g`` (the former form;
    its FOH discretisation error at 1e9× the soil's stiffness is ~1e-5)."""
    soil = _Soil(6)
    building = _attached(soil, 1e9 * soil.stiffness.max())
    ss = SoilStateSpace.for_branch(soil, ["P1"], DT, building=building)
    assert ss.input_names == ["g0", "g1", "ug[P1]", "V[P1]", "Mot[P1]"]
    assert ss.m == 6 + 3
    bj, mj = building.coupling, np.diag(building.masses)
    load = np.hstack([soil.load, bj.T @ building.masses[:, None]])
    rigid = SoilStateSpace(soil.stiffness, soil.damping,
                           np.hstack([-load, -soil.readout["P1"].T]), DT,
                           M_star=soil.mass + bj.T @ mj @ bj, out_pos=soil.readout["P1"],
                           out_acc=soil.readout["P1"])
    u = _inputs(2000, 5)
    y, y_ref = ss.simulate(u), rigid.simulate(u)
    assert np.abs(y - y_ref).max() < 1e-4 * np.abs(y_ref).max(axis=0).min()
    # the record through a load group that carries it: the same model, one input fewer
    shared = SoilStateSpace.for_branch(soil, ["P1"], DT, building=building, ground_group=1)
    assert shared.input_names == ["g0", "g1", "V[P1]", "Mot[P1]"]
    u_shared = u[:, [0, 1, 3, 4]].copy()
    u_shared[:, 1] = u[:, 2]
    u_both = u.copy()
    u_both[:, 1] = u[:, 2]
    np.testing.assert_allclose(shared.simulate(u_shared), ss.simulate(u_both), rtol=1e-12,
                               atol=1e-12 * np.abs(y).max())
    # a flexible one does not: its storeys isolate the soil from part of its mass
    flexible = SoilStateSpace.for_branch(soil, ["P1"], DT,
                                         building=_attached(soil, soil.stiffness.max()))
    assert np.abs(flexible.simulate(u) - y_ref).max() > 0.01 * np.abs(y_ref).max()


def _nrt_stats():
    try:
        from numba.core.runtime import _nrt_python as nrt
        from numba.core.runtime import rtsys
    except ImportError:  # pragma: no cover
        pytest.skip("numba NRT internals unavailable")
    if not nrt.memsys_stats_enabled():
        nrt.memsys_enable_stats()
    return rtsys.get_allocation_stats


@njit
def _drive(kernels, arrays, state, u, y, yp, n):
    for _ in range(n):
        kernels.step(*arrays, state, u, u, y)
        kernels.propagate(*arrays, state, u, yp)
        kernels.complete(*arrays, state, u, yp, y)
        kernels.output(*arrays, state, u, y)


@pytest.mark.parametrize("method", ["modal", "dense"])
def test_step_kernels_do_not_allocate(method: str) -> None:
    """Driven from compiled code (as the integrated loop will), the kernels allocate nothing:
    the NRT allocation count does not grow with the number of steps."""
    stats = _nrt_stats()
    k, c, b, t = _system(m=20, n_in=3, seed=6)
    ss = SoilStateSpace(k, c, b, DT, out_pos=t, out_acc=t, method=method)
    st = ss.new_state()
    u0 = np.ones(3) * 1e-3
    y = np.zeros(ss.n_out)
    yp = np.zeros(ss.n_out)
    _drive(ss.kernels, ss.arrays, st, u0, y, yp, 1)  # compile
    counts = []
    for n in (10, 1000):
        before = stats().alloc
        _drive(ss.kernels, ss.arrays, st, u0, y, yp, n)
        counts.append(stats().alloc - before)
    assert counts[0] == counts[1]
