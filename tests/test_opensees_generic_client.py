"""OpenSees' ``genericClient`` served by ``rtdst lab serve`` (design §11.13).

The sizes and message order a genericClient uses are facts from OpenSees'
``SRC/element/genericClient/GenericClient.cpp`` (``setupConnection``: ctrl disp/vel/accel of
the ``nb`` basic DOFs and one time, daq force of the basic DOFs, ``dataSize ≥ max(1 + 3nb + 1,
nb²)``; each step a predictor trial, ``getTangentStiff``, ``getDamp``, ``getForce``, the solved
trial, ``commitState``; matrices read from entry 0, column-major) and were checked against
openseespy's own element (its messages logged by a plain socket server).
"""

from __future__ import annotations

import importlib.util
import struct
import threading
from pathlib import Path

import numpy as np
import pytest

from rtdst.config import paper_config, with_overrides
from rtdst.config.loader import ConfigError
from rtdst.lab.base import LabSetup
from rtdst.lab.factory import lab_from_config
from rtdst.lab.network import ChannelMap, LabServer, ServeOptions
from rtdst.lab.network.channels import BaseInertia
from rtdst.lab.network.controller import take_readings
from rtdst.substructures.building import build_building
from simapp_peer import PeerClient

EXAMPLE = Path(__file__).parent.parent / "examples" / "opensees_generic_client.py"
GET_FORCE, GET_INITIAL_STIFF, GET_TANGENT_STIFF, GET_DAMP, GET_MASS = 10, 12, 13, 14, 15
SET_TRIAL, COMMIT, DIE = 3, 5, 99


def _opensees_config(**units):
    over = {"test.network.channels": "opensees"}
    over.update({f"test.network.units.{k}": v for k, v in units.items()})
    return with_overrides(paper_config(), over)


def test_the_presets_announce_what_a_generic_client_announces():
    """``opensees``: nb = 1 (the platform's translation) → ID ``(1, 1, 1, 0, 1 | 0, 0, 0, 1, 0
    | 256)``; ``opensees-rocking``: nb = 2 → ``(2, 2, 2, 0, 1 | 0, 0, 0, 2, 0 | 256)``: what
    ``GenericClient::setupConnection`` sends with its default dataSize 256."""
    for name, nb in (("opensees", 1), ("opensees-rocking", 2)):
        cfg = with_overrides(paper_config(), {"test.network.channels": name})
        cmap = ChannelMap.resolve(cfg.test.network, 4)
        assert cmap.sizes.ctrl == (nb, nb, nb, 0, 1) and cmap.sizes.daq == (0, 0, 0, nb, 0)
        assert cmap.sizes.data_size == 256
        assert cmap.base_dofs == tuple(range(nb)) and cmap.step_at_commit
    default = ChannelMap.resolve(paper_config().test.network, 4)
    assert default.base_dofs == () and not default.step_at_commit


def test_an_unknown_preset_or_one_given_with_ctrl_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"unknown preset 'opensess' \(known: opensees, "
                                          r"opensees-rocking\)"):
        with_overrides(paper_config(), {"test.network.channels": "opensess"})
    with pytest.raises(ConfigError, match=r"gives ctrl and daq: leave test\.network\.ctrl out"):
        with_overrides(paper_config(), {"test.network.channels": "opensees",
                                        "test.network.ctrl.time": []})


def test_base_shear_and_moment_are_the_floors_inertia_less_the_rigid_bodys():
    """Two floors, m = (1, 2) kg at h = (3, 5) m, floor accelerations (0.5, 0.25), command
    0.1, rocking 0.01 (Σm = 3, Σmh = 13, Σmh² = 1·9 + 2·25 = 59): base shear 1·0.5 + 2·0.25
    − 3·0.1 − 13·0.01 = 0.57 N, base moment 3·0.5 + 10·0.25 − 13·0.1 − 59·0.01 = 2.11 N·m."""
    inertia = BaseInertia.of(np.array([1.0, 2.0]), np.array([3.0, 5.0]))
    assert np.allclose(inertia.mass, [[3.0, 13.0], [13.0, 59.0]])
    assert not inertia.stiffness.any()
    buffer = np.array([0.5, 0.25, 0.1, 0.0, 0.0, 0.0, 0.0])  # a_floor (2), table, u_floor (2)
    ext = np.zeros(3 * 2 + 6)
    take_readings(ext, buffer, np.array([7.0, 8.0]), inertia.weights, inertia.mass, 0.1,
                  0.01, 0.25)
    assert ext[7:9].tolist() == [7.0, 8.0] and ext[9] == 0.25
    assert ext[10] == pytest.approx(0.57)
    assert ext[11] == pytest.approx(2.11)


def test_mass_and_stiffness_replies_in_wire_units_column_major():
    """Paper S1 at the platform's translation and rotation, kN and mm on the wire (moment
    kN·mm, rotation rad): mass in kN·s²/mm = 1e6 kg for the translation, kN·s² = 1e3 kg·m
    for the coupling and kN·mm·s² = 1 kg·m² for the rotational inertia; the static stiffness
    at the base zero."""
    cfg = with_overrides(paper_config(), {"test.network.channels": "opensees-rocking",
                                          "test.network.units.disp": "mm",
                                          "test.network.units.force": "kN",
                                          "test.network.units.vel": "mm/s",
                                          "test.network.units.accel": "mm/s2"})
    s1 = build_building(cfg.buildings[0])
    cmap = ChannelMap.resolve(cfg.test.network, s1.n)
    k, m = cmap.wire_matrices(BaseInertia.of(s1.masses, s1.heights))
    total, first, second = (float(s1.masses.sum()), float(s1.masses @ s1.heights),
                            float(s1.masses @ s1.heights**2))
    assert total == pytest.approx(6640.0)
    assert m == pytest.approx([total * 1e-6, first * 1e-3, first * 1e-3, second])
    assert not k.any()
    assert cmap.ctrl_factor.tolist() == [1e-3, 1.0, 1e-3, 1.0, 1e-3, 1.0, 1.0]
    assert cmap.daq_factor.tolist() == [1e3, 1e3 * 1e-3]


def _step(peer: PeerClient, x: float, v: float, a: float, t: float) -> float:
    """One OpenSees Newmark step as genericClient sends it (``algorithm Linear``); the
    ``getForce`` reply."""
    peer.send(SET_TRIAL, (x, v, 0.0, t))  # the predictor: OpenSees' own, not the step's
    peer.send(GET_TANGENT_STIFF)
    peer.recv()
    peer.send(GET_DAMP)
    assert not any(peer.recv())
    peer.send(GET_FORCE)
    force = peer.recv()[0]
    peer.send(GET_DAMP)
    peer.recv()
    peer.send(SET_TRIAL, (x, v, a, t))
    peer.send(COMMIT, (x, v, a, t))
    return force


def test_lockstep_steps_at_each_commit_and_answers_the_force_extrapolated(tmp_path):
    """A client that sends what genericClient sends: the table steps once per commit with the
    solved trial's acceleration (the predictor's is never stepped), and each ``getForce`` is
    S1's base shear less ``Σm ü_c`` from the same ideal lab stepped in this process,
    extrapolated from the last two steps to the trial's, in kN; ``getMass`` is ``Σm`` in
    kN·s²/m."""
    cfg = _opensees_config(force="kN")
    s1 = build_building(cfg.buildings[0])
    cmap = ChannelMap.resolve(cfg.test.network, s1.n)
    inertia = BaseInertia.of(s1.masses, s1.heights)
    server = LabServer(lambda: lab_from_config(cfg, s1, None, "ideal"), cmap,
                       ServeOptions(loop_dt=1 / 1024, port=0, realtime=False,
                                    record_dir=tmp_path, max_sessions=1),
                       inertia=inertia, log=lambda line: None)
    _, port = server.bind()
    server.prepare()  # compiled before the client connects
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    commands = 0.5 * np.sin(np.arange(1, 9) * 0.3)
    try:
        peer = PeerClient("127.0.0.1", port)
        peer.send_id((1, 1, 1, 0, 1), (0, 0, 0, 1, 0), 256)
        peer.send(SET_TRIAL)  # the domain's first update
        peer.send(GET_MASS)
        assert peer.recv()[0] == pytest.approx(6640.0 / 1e3)
        peer.send(GET_INITIAL_STIFF)
        assert not any(peer.recv())
        forces = [_step(peer, 0.0, 0.0, a, (i + 1) / 1024) for i, a in enumerate(commands)]
        peer.send(DIE)
        peer.close()
        thread.join(30)
    finally:
        server.close()
    lab = lab_from_config(cfg, s1, None, "ideal")
    lab.open(LabSetup(1 / 1024, s1.n))
    q = []
    for i, a in enumerate(commands):
        lab.command(i, a)
        q.append(float(s1.masses @ lab.measure().floor_acceleration) - 6640.0 * a)
    lab.close()
    q = np.array(q) / 1e3
    expected = np.concatenate([[0.0], 2 * q[:-1] - np.concatenate([[0.0], q[:-2]])])
    assert np.allclose(forces, expected, rtol=1e-12, atol=1e-12), (forces, expected)
    assert server.sessions[0].completed and server.sessions[0].updates == 1 + 2 * 8


def _example():
    spec = importlib.util.spec_from_file_location("opensees_generic_client", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generic_client_served_by_rtdst_matches_s1_modelled_in_opensees(monkeypatch):
    """The example (2 s of El Centro at 1/1024 s): the platform on its soil spring with S1 a
    genericClient served by ``rtdst lab serve --lab ideal --no-realtime --channels opensees``,
    against the same OpenSees model with S1 in OpenSees. Issue's bound: NRMS ≤ 1 % for the
    platform's displacement and the base shear (measured 0.05 % and 0.09 %: the force
    extrapolated over one step is what is left)."""
    from conftest import opensees

    opensees()
    monkeypatch.setenv("RTDST_EXAMPLE_QUICK", "1")
    module = _example()
    assert module.QUICK
    nrms = module.main()
    assert set(nrms) == {"platform_displacement", "base_shear"}
    assert nrms["platform_displacement"] <= 1.0 and nrms["base_shear"] <= 1.0, nrms


def test_the_id_message_is_what_the_preset_expects():
    """The ID a genericClient of one basic DOF sends, packed as OpenSees packs an ``ID``
    (int32), is accepted by the preset's sizes."""
    from rtdst.lab.network.simapp import Sizes

    raw = struct.pack("<11i", 1, 1, 1, 0, 1, 0, 0, 0, 1, 0, 256)
    cmap = ChannelMap.resolve(_opensees_config().test.network, 4)
    assert Sizes.decode(raw).mismatch(cmap.sizes) == ""
