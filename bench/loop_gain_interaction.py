"""Off-line loop gain of the feed-forward of a yielding specimen's pull (design §12.6.2) over
the ±30 % grid of the virtual lab's servo frequency, servo damping and pure delay.

    .venv/bin/python bench/loop_gain_interaction.py [--json PATH | --no-json]

While S1's first storey yields (its tangent ``α k₁``) the feed-forward closes a loop through
the table, ``L = (H_lab/H_model − 1) · G_r (1 − α) k₁ Δ₁/a_t``: ``G_r`` the table's response to
the storey's residual force, ``Δ₁/a_t`` the shadow's storey drift per unit table
acceleration, and ``H_lab/H_model − 1`` what the identified model misses of the lab's
closed-form response (delay, servo, band, the elastic specimen's CSI), its mean phase slope
over 1–10 Hz taken out (the outer loop absorbs a delay). ``|L| < 1`` everywhere: the loop
cannot destabilise. The same figures of the specimen's own loop, ``G_r (1 − α) k₁ Δ₁/a_t``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from rtdst.config import paper_config, with_overrides
from rtdst.lab.factory import specimen_for, table_model
from rtdst.lab.virtual import table_filter
from rtdst.realtime.compensation.interaction import residual_path
from rtdst.realtime.inverse import forward_filter
from rtdst.substructures.building import shear_stiffness_matrix
from rtdst.workflow import build


def lab_response(cfg, building, freq: np.ndarray) -> np.ndarray:
    """The virtual lab's command → table acceleration, closed form: delay, servo and band
    (:func:`rtdst.lab.virtual.table_filter`), CSI of the elastic specimen on the table under
    its tracking loop (the coupled ``[e, q]`` system, ``a_t = a_s − ë``)."""
    table = table_model(cfg)
    sp = specimen_for(cfg, building)
    a, b, c, d = table_filter(table)
    m = sp.masses
    n = m.size
    wc = 2 * np.pi * table.csi_loop_frequency
    mb = np.block([[np.array([[table.table_mass + m.sum()]]), -m[None, :]],
                   [-m[:, None], np.diag(m)]])
    cb = np.zeros((n + 1, n + 1))
    cb[0, 0] = 2 * table.csi_loop_damping * wc * table.table_mass
    cb[1:, 1:] = sp.damping
    kb = np.zeros((n + 1, n + 1))
    kb[0, 0] = wc * wc * table.table_mass
    kb[1:, 1:] = shear_stiffness_matrix(sp.k1)
    load = np.concatenate([[0.0], m])
    out = np.empty(freq.size, complex)
    for i, s in enumerate(2j * np.pi * freq):
        servo = (c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d)[0, 0]
        x = np.linalg.solve(s * s * mb + s * cb + kb, -load)
        out[i] = np.exp(-s * table.delay) * servo * (1.0 - s * s * x[0])
    return out


def paper_table():
    """The paper configuration (1 s of record), its physical building S1 and the table model
    the compensation was identified on."""
    base = with_overrides(paper_config(), {"ground_motion.duration": 1.0})
    return base, build(base).building("S1"), base.test.table_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "loop_gain")
    args = parser.parse_args()
    base, s1, tm = paper_table()
    freq = np.geomspace(0.1, 60.0, 600)
    s = 2j * np.pi * freq
    fp = tm.force_path
    a, b, c, d = residual_path(s1, fp.mass, fp.loop_frequency, fp.loop_damping)
    g_r1 = np.array([(c @ np.linalg.solve(x * np.eye(a.shape[0]) - a, b) + d)[0, 0]
                     for x in s])
    k = np.array(s1.k1, float)
    k[0] *= s1.alpha
    kt, mm = shear_stiffness_matrix(k), np.diag(s1.masses)
    drift = np.array([np.linalg.solve(x * x * mm + x * s1.damping_matrix + kt,
                                      -np.asarray(s1.masses))[0] for x in s])
    own = g_r1 * (1 - s1.alpha) * s1.k1[0] * drift
    model = forward_filter(tm, 1.0 / base.analysis.rate_hz).response(freq) * np.exp(-s * tm.delay)
    v = base.test.virtual_lab
    band = (freq > 1.0) & (freq < 10.0)
    rows = []
    for fs, zs, ds in itertools.product((0.7, 1.0, 1.3), repeat=3):
        cfg = with_overrides(base, {"test.virtual_lab.servo_frequency": v.servo_frequency * fs,
                                    "test.virtual_lab.servo_damping": v.servo_damping * zs,
                                    "test.virtual_lab.delay": v.delay * ds})
        ratio = lab_response(cfg, s1, freq) / model
        slope = np.polyfit(2 * np.pi * freq[band], np.unwrap(np.angle(ratio[band])), 1)[0]
        gain = np.abs((ratio * np.exp(-1j * 2 * np.pi * freq * slope) - 1.0) * own)
        rows.append({"servo_frequency_factor": fs, "servo_damping_factor": zs,
                     "delay_factor": ds, "max_loop_gain": float(gain.max()),
                     "at_hz": float(freq[int(np.argmax(gain))])})
        print(f"  servo f ×{fs:.1f}, ζ ×{zs:.1f}, delay ×{ds:.1f}: max |L| "
              f"{gain.max():.3f} at {freq[int(np.argmax(gain))]:.2f} Hz")
    worst = max(r["max_loop_gain"] for r in rows)
    print(f"the specimen's own loop: max {np.abs(own).max():.3f} at "
          f"{freq[int(np.argmax(np.abs(own)))]:.2f} Hz; worst |L| over the grid {worst:.3f}")
    write_json({"benchmark": "loop gain of the feed-forward of the specimen's pull "
                             "(design §12.6.2) over the ±30 % grid",
                "own_loop_max": float(np.abs(own).max()), "worst_loop_gain": worst,
                "points": rows, "machine": machine()}, args.json)


if __name__ == "__main__":
    main()
