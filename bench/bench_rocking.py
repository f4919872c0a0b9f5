"""The rocking-to-table equivalences on the paper's seven cases (design §12.8).

    .venv/bin/python bench/bench_rocking.py [--labs perfect,default]
        [--variants base_shear,first_mode,modal:0,modal:0.05,modal:0.1,exact]
        [--json PATH | --no-json]

Each variant of ``[test] rocking_equivalence`` (``modal:ζ`` the modal filter with its poles'
damping floor ζ; ``exact`` the virtual lab applying the rocking itself, the reference) on each
case, with a *perfect* table (no delay, dynamics, CSI or noise; the model method on a
zero-delay model, no outer loop or observer) and/or the *default* virtual lab: S1's NRMS, peak
error and lag against the monolithic simulation per response, and the table's J1, J2 and
J2_achieved. Deterministic; real time off.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from rtdst.campaign.paper import PAPER_PROGRAMME
from rtdst.config import paper_config, with_overrides
from rtdst.results import compare
from rtdst.results.criteria import criteria
from rtdst.workflow import build, excitation_for, run_test, simulate

PERFECT = {"test.virtual_lab.delay": 0.0, "test.virtual_lab.servo": False,
           "test.virtual_lab.band": [], "test.virtual_lab.csi": False,
           "test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0,
           "test.compensation.adaptive_delay": False,
           "test.compensation.model.disturbance_ratio": 0.0,
           "test.table_model.delay": 0.0, "test.table_model.gain": 1.0,
           "test.table_model.poles": [], "test.table_model.zeros": [],
           "test.table_model.highpass": []}
"""A table that does what it is told: every lab effect off, nothing to compensate."""


def variant_overrides(variant: str) -> dict:
    """``base_shear``, ``first_mode``, ``modal:ζ`` or ``exact`` as configuration overrides."""
    if variant == "exact":
        return {"test.virtual_lab.exact_rocking": True}
    name, _, floor = variant.partition(":")
    over: dict = {"test.rocking_equivalence": name}
    if floor:
        over["test.rocking_damping_floor"] = float(floor)
    return over


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labs", default="perfect,default")
    parser.add_argument("--variants",
                        default="base_shear,first_mode,modal:0,modal:0.05,modal:0.1,exact")
    add_json_option(parser, "rocking")
    args = parser.parse_args()
    labs, variants = args.labs.split(","), args.variants.split(",")
    t0 = time.perf_counter()
    rows = []
    for record, pga in PAPER_PROGRAMME:
        case = {"ground_motion.record": record, "ground_motion.pga_g": pga}
        model = build(with_overrides(paper_config(), case))
        exc = excitation_for(model)
        sim = simulate(model, exc)
        for lab in labs:
            if lab not in ("perfect", "default"):
                raise SystemExit(f"--labs: unknown lab {lab!r} (perfect, default)")
            for variant in variants:
                over = case | (PERFECT if lab == "perfect" else {}) | variant_overrides(variant)
                ts = run_test(build(with_overrides(paper_config(), over)), exc)
                s1 = compare(ts, sim)["S1"]
                crit = criteria(ts, sim)
                responses = {k: {"nrms_pct": m["nrms_pct"], "peak_error_pct": m["error_pct"],
                                 "lag_ms": float(m["delay_ms"])} for k, m in s1.items()}
                worst_nrms = max(m["nrms_pct"] for m in responses.values())
                worst_peak = max(abs(m["peak_error_pct"]) for m in responses.values())
                rows.append({"case": f"{record}-{pga:g}g", "lab": lab, "variant": variant,
                             "s1": responses, "worst_nrms_pct": worst_nrms,
                             "worst_peak_error_pct": worst_peak, "J1_ms": crit["J1"],
                             "J2_pct": crit["J2"], "J2_achieved_pct": crit.get("J2_achieved"),
                             "completed": not bool(crit["partial"])})
                print(f"{record:10s} {pga:4.2f} g {lab:8s} {variant:11s}: S1 NRMS ≤ "
                      f"{worst_nrms:5.2f} %, |peak err| ≤ {worst_peak:4.2f} %; J2 "
                      f"{crit['J2']:5.2f} %", flush=True)
    write_json({"benchmark": "rocking equivalences on the paper's seven cases (design §12.8)",
                "labs": labs, "variants": variants, "rows": rows,
                "wall_s": time.perf_counter() - t0, "machine": machine()}, args.json)


if __name__ == "__main__":
    main()
