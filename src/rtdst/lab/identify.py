"""Identification of the shaking table: drive, frequency response, low-order model
(design §12.1).

1. **Drive** — band-limited Gaussian noise (flat amplitude inside ``band``, none outside,
   seeded), with raised-cosine ramps at both ends, scaled to an RMS acceleration and checked
   against the table limits (acceleration, and the velocity and displacement of its double
   integral) before a single step is sent.
2. **Response** — the lab is driven open loop (specimen on the table, as in a test) and the
   achieved table acceleration is recorded; the H1 estimate ``H = P_ca / P_cc`` and the
   coherence come from Welch-averaged spectra (:func:`scipy.signal.csd`,
   :func:`scipy.signal.coherence`).
3. **Model** — a pure delay and a few second-order sections,

       H(s) = K e^{−sτ} Π_i ω_i² / (s² + 2ζ_i ω_i s + ω_i²)         (poles)
                        Π_j (s² + 2ζ_j ω_j s + ω_j²) / ω_j²         (zeros)
                        Π_l s² / (s² + 2ζ_l ω_l s + ω_l²)           (high-pass)

   fitted by :func:`scipy.optimize.least_squares` to ``log(H_model / H)`` (log-magnitude
   and phase error together) weighted by the coherence, over the frequencies of the band
   where the coherence is at least ``min_coherence``. The fit's quality is its largest
   magnitude (dB) and phase (degrees) error over that band.

The result is a :class:`TableModelFit`, written as a ``[test.table_model]`` section
(:meth:`TableModelFit.toml`) that the model-based compensation inverts (design §12.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.signal

from rtdst import interrupts
from rtdst.lab.base import Lab, LabSetup, TableLimits
from rtdst.lab.stopping import LabStop

Section = tuple[float, float]
"""A second-order section ``(frequency in Hz, damping ratio)``."""


# --------------------------------------------------------------------------- the model
def section_response(s: np.ndarray, f: float, zeta: float, kind: str) -> np.ndarray:
    """``ω²/(s²+2ζωs+ω²)`` (``pole``), its inverse (``zero``) or ``s²/(…)`` (``highpass``)."""
    w = 2.0 * np.pi * f
    den = s * s + 2.0 * zeta * w * s + w * w
    if kind == "pole":
        return w * w / den
    if kind == "zero":
        return den / (w * w)
    return s * s / den


@dataclass
class TableModelFit:
    """A fitted table model (module docstring) and the quality of its fit.

    ``delay`` s, ``gain``, ``poles``/``zeros``/``highpass`` lists of ``(f Hz, ζ)``; ``band``
    (Hz) where it was fitted, ``max_magnitude_error_db`` and ``max_phase_error_deg`` there;
    ``source`` says how it was obtained.
    """

    delay: float
    gain: float = 1.0
    poles: list[Section] = field(default_factory=list)
    zeros: list[Section] = field(default_factory=list)
    highpass: list[Section] = field(default_factory=list)
    band: tuple[float, float] = (0.0, 0.0)
    max_magnitude_error_db: float = float("nan")
    max_phase_error_deg: float = float("nan")
    source: str = ""

    def response(self, freq: np.ndarray, with_delay: bool = True) -> np.ndarray:
        """``H(j 2π f)`` at ``freq`` (Hz)."""
        s = 2j * np.pi * np.asarray(freq, dtype=float)
        h = self.gain * (np.exp(-s * self.delay) if with_delay else np.ones_like(s))
        for kind, sections in (("pole", self.poles), ("zero", self.zeros),
                               ("highpass", self.highpass)):
            for f, z in sections:
                h = h * section_response(s, f, z, kind)
        return h

    @property
    def servo(self) -> Section | None:
        """The first pole pair — the actuator's (servo) frequency and damping."""
        return self.poles[0] if self.poles else None

    def as_dict(self) -> dict:
        """The ``[test.table_model]`` fields (TOML-ready)."""
        return {"delay": self.delay, "gain": self.gain,
                "poles": [list(p) for p in self.poles], "zeros": [list(z) for z in self.zeros],
                "highpass": [list(h) for h in self.highpass], "band": list(self.band),
                "max_magnitude_error_db": self.max_magnitude_error_db,
                "max_phase_error_deg": self.max_phase_error_deg, "source": self.source}

    def toml(self) -> str:
        """The model as a ``[test.table_model]`` TOML section."""
        from rtdst.config.loader import to_toml

        return "[test.table_model]\n" + to_toml(self.as_dict())


# --------------------------------------------------------------------------- drive
def drive_signal(dt: float, duration: float, band: tuple[float, float], rms: float,
                 seed: int = 0, ramp: float = 2.0, knee: float = 1.0) -> np.ndarray:
    """Band-limited Gaussian noise of RMS ``rms`` (m/s²) inside ``band`` (Hz), seeded.

    The acceleration spectrum is flat above ``knee`` (Hz) and falls as ``f²`` below it (flat
    displacement), so that the table's stroke stays small; the displacement is tapered by
    raised-cosine ramps of ``ramp`` s, so the table starts and ends at rest (zero
    displacement, velocity and acceleration), and the acceleration is its exact second
    derivative (spectral).
    """
    n = round(duration / dt)
    lo, hi = band
    if not 0.0 <= lo < hi <= 0.5 / dt:
        raise ValueError(f"identification band must satisfy 0 ≤ low < high ≤ Nyquist "
                         f"{0.5 / dt:g} Hz, got {band}")
    if n < 64:
        raise ValueError(f"identification drive of {duration} s is too short")
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    omega2 = (2 * np.pi * f) ** 2
    inside = (f >= max(lo, f[1])) & (f <= hi)
    shape = np.where(inside, np.minimum(1.0, (f / knee) ** 2), 0.0)
    disp = np.fft.irfft(np.where(inside, -spec * shape / np.where(inside, omega2, 1.0), 0.0), n)
    m = min(n // 4, round(ramp / dt))
    w = np.ones(n)
    if m > 0:
        rise = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
        w[:m], w[n - m:] = rise, rise[::-1]
    acc = np.fft.irfft(-omega2 * np.fft.rfft(disp * w), n)
    return acc * (rms / float(np.sqrt(np.mean(acc**2))))


def check_drive(drive: np.ndarray, dt: float, limits: TableLimits) -> None:
    """Refuse a drive whose acceleration, or the velocity or displacement of its double
    integral (trapezoid, from rest), exceeds the table limits."""
    v = np.concatenate([[0.0], np.cumsum(0.5 * dt * (drive[1:] + drive[:-1]))])
    x = np.concatenate([[0.0], np.cumsum(0.5 * dt * (v[1:] + v[:-1]))])
    for name, values, bound in (("acceleration", drive, limits.acceleration),
                                ("velocity", v, limits.velocity),
                                ("displacement", x, limits.displacement)):
        peak = float(np.abs(values).max())
        if peak > bound:
            raise ValueError(f"identification drive: peak {name} {peak:.4g} exceeds the table "
                             f"limit {bound:.4g}; lower --rms or raise the band's low edge")


def run_drive(lab: Lab, drive: np.ndarray, dt: float, n_floors: int,
              limits: TableLimits | None = None, building: str = "S1") -> np.ndarray:
    """Send ``drive`` open loop; return the measured table acceleration at every step.

    A stop signal (design §9.3), read before every step, brings the table to rest inside
    its limits (:class:`~rtdst.lab.stopping.LabStop`) and raises
    :class:`~rtdst.interrupts.StopSignal`."""
    limits = TableLimits() if limits is None else limits
    achieved = np.empty(drive.size)
    interrupts.interruptible(lab.warmup)
    stop = LabStop(lab, limits, dt)
    flag = interrupts.STOP
    interrupts.check_stop()
    lab.open(LabSetup(dt, n_floors, drive.size, limits, building))
    try:
        for k, c in enumerate(drive):
            if flag[0]:
                _stop_table(stop, k)
            lab.command(k, float(c))
            achieved[k] = lab.measure().table_acceleration
    finally:
        lab.close()
    return achieved


def _stop_table(stop: LabStop, step: int) -> None:
    """The planned safe stop from where the drive is, then the stop signal raised."""
    signum = interrupts.honour()
    values, _ = stop.commands()
    with interrupts.phase("the table is ramping down to rest, the safe way out"):
        for i, a in enumerate(values):
            stop.send(step + i, float(a))
    raise interrupts.StopSignal(signum)


# --------------------------------------------------------------------------- estimate + fit
@dataclass
class FrequencyResponse:
    """H1 estimate ``response`` and ``coherence`` at ``frequency`` (Hz)."""

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray


def frequency_response(command: np.ndarray, achieved: np.ndarray, dt: float,
                       segment: float = 16.0) -> FrequencyResponse:
    """H1 = P_ca / P_cc and coherence by Welch averaging (Hann, 50 % overlap) over
    segments of ``segment`` s."""
    nper = min(command.size, round(segment / dt))
    f, p_cc = scipy.signal.welch(command, 1.0 / dt, nperseg=nper)
    _, p_ca = scipy.signal.csd(command, achieved, 1.0 / dt, nperseg=nper)
    _, coh = scipy.signal.coherence(command, achieved, 1.0 / dt, nperseg=nper)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = p_ca / p_cc
    return FrequencyResponse(f, h, coh)


def _unpack(p: np.ndarray, n_poles: int, n_zeros: int, n_hp: int) -> TableModelFit:
    secs = [(math.exp(p[2 + 2 * i]), math.exp(p[3 + 2 * i]))
            for i in range(n_poles + n_zeros + n_hp)]
    return TableModelFit(delay=float(p[0]), gain=math.exp(p[1]), poles=secs[:n_poles],
                         zeros=secs[n_poles:n_poles + n_zeros],
                         highpass=secs[n_poles + n_zeros:])


def fit_table_model(fr: FrequencyResponse, band: tuple[float, float], *, poles: int = 1,
                    zeros: int = 0, highpass: int = 0, min_coherence: float = 0.9,
                    guess: TableModelFit | None = None) -> TableModelFit:
    """Least-squares fit of the model (module docstring) to ``fr`` inside ``band`` (Hz).

    ``poles``/``zeros``/``highpass``: numbers of second-order sections; ``guess`` an initial
    model with those numbers of sections (default: the delay from the phase slope, the poles
    above the band's middle, zeros and high-passes spread over the band).
    """
    f, h, coh = fr.frequency, fr.response, fr.coherence
    use = (f >= band[0]) & (f <= band[1]) & (coh >= min_coherence) & np.isfinite(h) & (h != 0)
    if np.count_nonzero(use) < 2 * (2 + 2 * (poles + zeros + highpass)):
        raise ValueError(f"table identification: too few frequencies with coherence ≥ "
                         f"{min_coherence} in {band} Hz to fit the model")
    f, h, w = f[use], h[use], np.sqrt(coh[use])
    if guess is None:
        phase = np.unwrap(np.angle(h))
        slope = np.polyfit(2 * np.pi * f, phase, 1)[0]
        hi = f.max()
        lo = max(f.min(), 1e-3)
        secs = ([(0.6 * hi, 0.7)] * poles
                + [(float(x), 0.1) for x in np.geomspace(lo, hi, zeros + 2)[1:-1]]
                + [(lo, 0.7)] * highpass)
        guess = TableModelFit(delay=max(0.0, -slope - poles * 1.4 / (2 * np.pi * 0.6 * hi)),
                              gain=float(np.median(np.abs(h))), poles=secs[:poles],
                              zeros=secs[poles:poles + zeros], highpass=secs[poles + zeros:])
    p0 = [guess.delay, math.log(guess.gain)]
    for sf, sz in [*guess.poles, *guess.zeros, *guess.highpass]:
        p0 += [math.log(sf), math.log(sz)]

    def residual(p: np.ndarray) -> np.ndarray:
        r = np.log(_unpack(p, poles, zeros, highpass).response(f) / h)
        r = r.real + 1j * ((r.imag + np.pi) % (2 * np.pi) - np.pi)
        return np.concatenate([w * r.real, w * r.imag])

    sol = scipy.optimize.least_squares(residual, np.array(p0), method="lm", x_scale="jac")
    model = _unpack(sol.x, poles, zeros, highpass)
    err = model.response(f) / h
    model.band = (float(f.min()), float(f.max()))
    model.max_magnitude_error_db = float(np.abs(20 * np.log10(np.abs(err))).max())
    model.max_phase_error_deg = float(np.abs(np.degrees(np.angle(err))).max())
    return model


def identify_model(fr: FrequencyResponse, band: tuple[float, float], *, pairs: int = 1,
                   highpass: bool = True, min_coherence: float = 0.9) -> TableModelFit:
    """The model in stages: delay + servo pole pair, then the high-pass (if ``highpass``),
    then up to ``pairs`` zero–pole pairs, each started at the frequency where the previous
    fit's log-error is largest (a specimen's fixed-base mode seen through the control–
    structure interaction is such a sharp zero–pole pair). Keeps the best fit (least
    maximum phase error) of the stages."""
    model = fit_table_model(fr, band, poles=1, min_coherence=min_coherence)
    best = model
    if highpass:
        lo = max(band[0], float(fr.frequency[1]))
        guess = TableModelFit(model.delay, model.gain, model.poles, [], [(lo, 0.7)])
        model = fit_table_model(fr, band, poles=1, highpass=1, guess=guess,
                                min_coherence=min_coherence)
        best = min(best, model, key=lambda m: m.max_phase_error_deg)
    f, h, coh = fr.frequency, fr.response, fr.coherence
    use = (f >= band[0]) & (f <= band[1]) & (coh >= min_coherence) & np.isfinite(h)
    for _ in range(pairs):
        err = np.abs(np.log(model.response(f[use]) / h[use]))
        feature = float(f[use][int(np.argmax(err))])
        taken = [p[0] for p in model.poles[1:]] + [z[0] for z in model.zeros]
        if any(abs(feature - t) < 0.1 * feature for t in taken):
            break
        guess = TableModelFit(model.delay, model.gain,
                              [*model.poles, (1.03 * feature, 0.03)],
                              [*model.zeros, (0.97 * feature, 0.03)], model.highpass)
        model = fit_table_model(fr, band, poles=len(guess.poles), zeros=len(guess.zeros),
                                highpass=len(guess.highpass), guess=guess,
                                min_coherence=min_coherence)
        best = min(best, model, key=lambda m: m.max_phase_error_deg)
    return best


def plot_fit(fr: FrequencyResponse, model: TableModelFit, path, f_max: float | None = None):
    """Bode plot — magnitude, phase with the fitted delay taken out, coherence — of the
    measured H1 (where the coherence exceeds 0.5) against the fitted model; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = fr.frequency
    keep = (f > 0) & (f <= (f_max or model.band[1] * 1.3))
    f, h, coh = f[keep], fr.response[keep], fr.coherence[keep]
    good = coh > 0.5
    hm = model.response(f)
    undelay = np.exp(2j * np.pi * f * model.delay)
    fig, (ax_m, ax_p, ax_c) = plt.subplots(3, 1, sharex=True, figsize=(8, 8),
                                           height_ratios=[2, 2, 1])
    ax_m.semilogx(f[good], 20 * np.log10(np.abs(h[good])), "k.", ms=2, label="measured (H1)")
    ax_m.semilogx(f, 20 * np.log10(np.abs(hm)), "r-", label="fitted model")
    ax_m.set_ylabel("magnitude (dB)")
    ax_p.semilogx(f[good], np.degrees(np.angle(h[good] * undelay[good])), "k.", ms=2)
    ax_p.semilogx(f, np.degrees(np.angle(hm * undelay)), "r-")
    ax_p.set_ylabel(f"phase + {1e3 * model.delay:.2f} ms delay (°)")
    ax_c.semilogx(f, coh, "b-")
    ax_c.set_ylabel("coherence")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel("frequency (Hz)")
    for ax in (ax_m, ax_p, ax_c):
        ax.grid(alpha=0.3, which="both")
        ax.axvspan(*model.band, color="g", alpha=0.05)
    ax_m.legend(fontsize=8)
    servo = model.servo
    fig.suptitle(f"Table model: delay {1e3 * model.delay:.2f} ms"
                 + ("" if servo is None else f", servo {servo[0]:.2f} Hz ζ {servo[1]:.3f}")
                 + f"; fit error ≤ {model.max_magnitude_error_db:.2f} dB, "
                   f"{model.max_phase_error_deg:.2f}°")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
