"""Identification of the shaking table (design §12.1): drive, H1 estimate, low-order fit."""

import numpy as np
import pytest
import scipy.linalg

from rtdst.config import paper_config
from rtdst.lab import TableLimits, VirtualLab
from rtdst.lab.identify import (
    check_drive,
    drive_signal,
    fit_table_model,
    frequency_response,
    identify_model,
    run_drive,
)
from rtdst.lab.virtual import Specimen, TableModel
from rtdst.realtime.inverse import InverseFilter
from rtdst.substructures.building import build_building, shear_stiffness_matrix

DT = 1.0 / 1024.0


def _specimen() -> Specimen:
    return Specimen.from_building(build_building(paper_config().buildings[0]))


def test_drive_is_band_limited_scaled_and_starts_and_ends_at_rest():
    x = drive_signal(DT, 30.0, (0.5, 20.0), 0.4, seed=2)
    assert np.sqrt(np.mean(x**2)) == pytest.approx(0.4, rel=1e-12)
    f = np.fft.rfftfreq(x.size, DT)
    power = np.abs(np.fft.rfft(x)) ** 2
    # the ramps leak a little power outside the band; nearly all of it is inside
    assert power[(f >= 0.45) & (f <= 20.5)].sum() / power.sum() > 0.999
    assert max(abs(x[0]), abs(x[-1])) < 1e-2 * np.abs(x).max()
    with pytest.raises(ValueError, match="displacement"):
        check_drive(x, DT, TableLimits(displacement=1e-4))
    with pytest.raises(ValueError, match="band"):
        drive_signal(DT, 10.0, (5.0, 1.0), 0.1)


def test_known_table_recovered_within_5_percent():
    """A virtual table of known delay, servo frequency and damping (no band, no CSI; the
    sensors' noise and quantisation on): the fit recovers all three within 5 %."""
    table = TableModel(delay=0.008, servo_frequency=15.0, servo_damping=0.6, band=None,
                       csi=False)
    lab = VirtualLab(_specimen(), table)
    drive = drive_signal(DT, 60.0, (0.2, 40.0), 0.5, seed=3)
    fr = frequency_response(drive, run_drive(lab, drive, DT, 4), DT, 8.0)
    fit = fit_table_model(fr, (0.3, 30.0), poles=1)
    f, zeta = fit.servo
    assert fit.delay == pytest.approx(0.008, rel=0.05)
    assert f == pytest.approx(15.0, rel=0.05)
    assert zeta == pytest.approx(0.6, rel=0.05)
    assert fit.max_phase_error_deg < 5.0


def test_csi_shows_the_specimens_fixed_base_mode():
    """With control–structure interaction the staged fit places a zero–pole pair at the
    specimen's fixed-base frequency (from its own eigenvalues, not the fit), within 2 %, and
    finds the table's 0.1 Hz high-pass within 10 %."""
    sp = _specimen()
    lab = VirtualLab(sp, TableModel())
    drive = drive_signal(DT, 240.0, (0.05, 40.0), 0.5, seed=1)
    fr = frequency_response(drive, run_drive(lab, drive, DT, 4), DT, 32.0)
    fit = identify_model(fr, (0.1, 30.0), pairs=2)
    w2 = scipy.linalg.eigh(shear_stiffness_matrix(sp.k1), np.diag(sp.masses),
                           eigvals_only=True)
    f1 = float(np.sqrt(w2[0]) / (2 * np.pi))
    assert any(abs(z[0] - f1) < 0.02 * f1 for z in fit.zeros)
    assert fit.highpass[0][0] == pytest.approx(0.1, rel=0.1)
    # its inverse undoes the model in the band: |Q H e^{sτ}| is the low-pass's own
    # 1/(1 + (f/f_c)²) (f_c = 100 Hz) within 0.5 % from 0.5 to 20 Hz (the high-pass,
    # inverted down to 0.3 of its corner, leaves 0.3 % at 0.5 Hz)
    q = InverseFilter.design(fit, DT, 100.0, 0.3, 0.15)
    freq = np.linspace(0.5, 20.0, 200)
    product = q.response(freq) * fit.response(freq, with_delay=False)
    np.testing.assert_allclose(np.abs(product), 1.0 / (1.0 + (freq / 100.0) ** 2), atol=0.005)


def test_a_stop_signal_during_the_drive_brings_the_table_to_rest_and_stops():
    """SIGTERM in the middle of the drive (design §9.3): no further drive step is sent, the
    planned safe stop is (its last command 0, the reference at rest within 1e-9), then
    StopSignal."""
    import os
    import signal

    from rtdst.interrupts import StopSignal, stop_signals

    class Counting(VirtualLab):
        drive_steps = 0

        def command(self, step: int, table_acceleration: float) -> None:
            Counting.drive_steps += 1
            if step == 500:
                os.kill(os.getpid(), signal.SIGTERM)  # recorded by the handler, not raised
            super().command(step, table_acceleration)

    lab = Counting(_specimen(), TableModel())
    safe: list[float] = []
    lab.safe_command = lambda k, a: (safe.append(a), VirtualLab.safe_command(lab, k, a))
    drive = drive_signal(DT, 4.0, (0.5, 20.0), 0.4, seed=1)
    with stop_signals(), pytest.raises(StopSignal, match="SIGTERM"):
        run_drive(lab, drive, DT, 4)
    assert Counting.drive_steps == 501  # step 500 was the last of the drive
    assert len(safe) > 0 and safe[-1] == 0.0
    a, v, x = lab.reference
    assert max(abs(a), abs(v), abs(x)) < 1e-9
