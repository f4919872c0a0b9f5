"""Off line: what each form of outer-loop correction can undo of a servo 30 % off the
identified one (design §12.9).

    .venv/bin/python bench/servo_mismatch.py [--json PATH | --no-json]

For each of the nine (servo frequency, damping) factors of the ±30 % grid (pure delay as
identified) the composite from the inverse's input to the table acceleration is
``M = F e^{sτ_F} H_lab/H_model`` (``H_lab`` the virtual lab's closed form, CSI included,
:func:`loop_gain_interaction.lab_response`; ``H_model`` the identified model, delay
included; ``F`` the inverse's low-pass with its horizon). A correction ``C`` is fitted by
least squares on ``C M ≈ 1`` over 0.3–20 Hz (weight 1 below 10 Hz, 0.3 above; the delay by a
grid of ±10 ms, the coefficients linear), and the weighted RMS and the largest ``|C M − 1|``
below 10 Hz are reported for: gain and delay (the outer loop before), + ``s²`` and ``s³`` on
the inverse's input (the adaptive time-series polynomial), ``1 + β₂ s²/D`` and
``1 + (β₁ s + β₂ s²)/D`` (the servo polynomial ``D`` of the model re-tuned; §12.9's form).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from loop_gain_interaction import lab_response, paper_table
from rtdst.config import with_overrides
from rtdst.realtime.compensation.servo import servo_polynomial
from rtdst.realtime.inverse import InverseFilter, forward_filter

FORMS = {
    "gain_delay": lambda s, d: [np.ones_like(s)],
    "ats_s2_s3": lambda s, d: [np.ones_like(s), s * s, s**3],
    "servo_beta2": lambda s, d: [np.ones_like(s), s * s / d],
    "servo_beta1_beta2": lambda s, d: [np.ones_like(s), s / d, s * s / d],
}


def fit(ratio: np.ndarray, cols: list[np.ndarray], s: np.ndarray, w: np.ndarray,
        low: np.ndarray) -> dict:
    """Best delay (grid) and linear coefficients of ``C = e^{sδ} Σ c_i cols_i``."""
    x = np.stack(cols, 1)
    xr = np.concatenate([x.real * w[:, None], x.imag * w[:, None]])
    best = None
    for d in np.linspace(-0.01, 0.01, 401):
        y = np.exp(-s * d) / ratio
        coef = np.linalg.lstsq(xr, np.concatenate([y.real * w, y.imag * w]), rcond=None)[0]
        miss = np.abs((x @ coef) * np.exp(s * d) * ratio - 1.0)
        err = float(np.sqrt(np.mean((miss * w) ** 2) / np.mean(w**2)))
        if best is None or err < best["weighted_rms"]:
            best = {"weighted_rms": err, "max_below_10hz": float(miss[low].max()),
                    "delay_ms": 1e3 * d, "coefficients": coef.tolist()}
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "servo_mismatch")
    args = parser.parse_args()
    base, s1, tm = paper_table()
    dt = 1.0 / base.analysis.rate_hz
    freq = np.linspace(0.3, 20.0, 400)
    s = 2j * np.pi * freq
    w = np.where(freq < 10.0, 1.0, 0.3)
    low = freq < 10.0
    inv = InverseFilter.design(tm, dt, 100.0, 1.0)
    fwd = forward_filter(tm, dt).response(freq)
    hp = np.prod([s * s / (s * s + 2 * z * 2 * np.pi * f * s + (2 * np.pi * f) ** 2)
                  for f, z in tm.highpass], axis=0)
    lowpass = inv.response(freq) * fwd / hp * np.exp(s * inv.tau_filter)
    model = fwd * np.exp(-s * tm.delay)
    wm, zm = servo_polynomial(tm)
    d = 1.0 + 2.0 * zm * s / wm + (s / wm) ** 2
    v = base.test.virtual_lab
    rows = []
    for fs, zs in itertools.product((0.7, 1.0, 1.3), repeat=2):
        cfg = with_overrides(base, {"test.virtual_lab.servo_frequency": v.servo_frequency * fs,
                                    "test.virtual_lab.servo_damping": v.servo_damping * zs})
        ratio = lab_response(cfg, s1, freq) / model * lowpass
        row = {"servo_frequency_factor": fs, "servo_damping_factor": zs,
               **{name: fit(ratio, form(s, d), s, w, low) for name, form in FORMS.items()}}
        rows.append(row)
        print(f"servo f ×{fs:.1f}, ζ ×{zs:.1f}: weighted RMS (max below 10 Hz) "
              + ", ".join(f"{n} {row[n]['weighted_rms']:.3f} ({row[n]['max_below_10hz']:.3f})"
                          for n in FORMS))
    write_json({"benchmark": "off-line fit of outer-loop corrections to a servo 30 % off "
                             "(design §12.9)", "points": rows, "machine": machine()}, args.json)


if __name__ == "__main__":
    main()
