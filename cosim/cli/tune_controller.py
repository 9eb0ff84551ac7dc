"""``tune controller``: the direct force controller tuned on the default plant, its
controller_fmu/tuned_gains.toml (or, with ``--zn``, zn_gains.toml) regenerated.

    exo-cosim tune controller [--report] [--out F] [--reuse F] [--zn [--plant NAME=V]]
    python tools/tune_controller.py ...            (the same command, as the gains files say)

The method and its simulations are :mod:`cosim.studies.tuning` (on the one monolithic loop,
:func:`cosim.exo.monolithic.closed_loop`); this module parses the options and calls it.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np

from controller_fmu import fuzzypd_model as ctl
from cosim.studies.tuning import (CASES, EXTRA_DELAY_STEPS, base_from, conditioning_table,
                                  design_delay_margins, entry_gains, evaluate, format_report,
                                  inner_loop_design, inner_loop_margins, inner_loop_radius,
                                  input_scalings, spectral_radius, tune_common_pd, tune_fuzzy,
                                  tune_pd, tune_zn, write_tuned, write_zn)
from plant_fmu import exoplant_model as plant

from .common import Parser

PROG = "tune_controller.py"
#: what the command does (its --help)
DESCRIPTION = ("Tune the direct force controller on the default plant; regenerate its "
               "tuned_gains.toml.")


def parse_plant(items: Sequence[str]) -> plant.PlantParameters:
    """``NAME=VALUE`` plant parameters (e.g. ``b=1``) on the default plant."""
    values = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in plant.PARAMETER_INFO:
            raise ValueError(f"--plant {item!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(plant.PARAMETER_INFO)}")
        values[name] = float(value)
    pp = plant.PlantParameters(**values)
    pp.validate()
    return pp


def main(argv=None, prog: str = PROG) -> int:
    parser = Parser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--report", action="store_true",
                        help="only print the RMS table of the values in the file")
    parser.add_argument("--out", default=None, help="file to write (default: "
                        "controller_fmu/tuned_gains.toml, with --zn zn_gains.toml)")
    parser.add_argument("--zn", action="store_true",
                        help="tune the Ziegler-Nichols PD baseline instead (writes "
                             "controller_fmu/zn_gains.toml unless --out)")
    parser.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                        help="with --zn: a plant parameter other than the default, e.g. b=1")
    parser.add_argument("--reuse", metavar="FILE", default=None,
                        help="take steps 1-2 and the common PD from FILE, redo step 3 only")
    args = parser.parse_args(argv)
    if args.zn:
        try:
            pp = parse_plant(args.plant)
        except (ValueError, plant.ParameterError) as err:
            parser.error(str(err))
        base = base_from(ctl.load_tuned_gains())
        print("Ziegler-Nichols PD per case")
        entries = tune_zn(base, pp)
        print("how well Ziegler-Nichols is conditioned, with joint friction")
        cond = conditioning_table(pp, base)
        out = Path(args.out or ctl.ZN_GAINS_FILE)
        write_zn(out, entries, pp, base, cond)
        print(f"wrote {out}")
        return 0
    if args.plant:
        parser.error("--plant goes with --zn")
    args.out = args.out or str(ctl.TUNED_GAINS_FILE)
    if args.report:
        print(format_report(evaluate(Path(args.out))))
        return 0
    t0 = time.perf_counter()
    pp = plant.PlantParameters()
    Kp2, Ki2 = inner_loop_design(pp)
    margins = inner_loop_margins(pp, Kp2, Ki2)
    radii = [inner_loop_radius(pp, Kp2, Ki2, d) for d in (1, 1 + EXTRA_DELAY_STEPS)]
    print(f"step 1, inner PI: Kp2 = {Kp2:.6g} V/(N.m), Ki2 = {Ki2:.6g} V/(N.m.s); "
          f"gain margin {margins[0]:.2f} dB, phase margin {margins[1]:.1f} deg; largest pole "
          f"{radii[0]:.4f}, {radii[1]:.4f} with one step more")
    joint = ctl.JointGains(Kp_star=1.0, Kd_star=0.01, Kp2=Kp2, Ki2=Ki2, Te_scale=1.0,
                           dTe_scale=1.0, dKp_scale=1.0, dKd_scale=1.0)
    base = ctl.ControllerParameters(shoulder=joint, elbow=joint)
    p_only = {m: (spectral_radius(m, (1.0, 1.0), (0.0, 0.0), (Kp2, Kp2), (Ki2, Ki2)),
                  spectral_radius(m, (10.0, 10.0), (0.0, 0.0), (Kp2, Kp2), (Ki2, Ki2)))
              for m in (0.0, 5.0, 10.0)}
    for m, (r1, r10) in p_only.items():
        print(f"Ziegler-Nichols check, P only: {m:g} kg: spectral radius {r1:.5f} (Kp = 1), "
              f"{r10:.5f} (Kp = 10)")
    if args.reuse:
        old = ctl.load_tuned_gains(Path(args.reuse))
        pd = {c["case"]: entry_gains(c) for c in old["conventional_pd"]}
        common = entry_gains(old["common_pd"])
        print(f"steps 2 and common PD taken from {args.reuse}")
    else:
        print("step 2, conventional PD per case")
        pd = {}
        for case in CASES:
            pd[case["name"]] = tune_pd(case, base)
            print(f"    -> {np.round(pd[case['name']], 5).tolist()}")
        print("reference: one PD for all cases")
        common = tune_common_pd(base)
        print(f"    -> {np.round(common, 5).tolist()}")
    print("step 3a, fuzzy input scalings (95th percentile onto the universe ends)")
    inputs = input_scalings(base, common)
    print(f"    -> {np.round(inputs, 6).tolist()}")
    print("step 3b, fuzzy PD (fixed for all cases)")
    fz = tune_fuzzy(base, inputs)
    print(f"    -> {np.round(fz, 5).tolist()}")
    out = Path(args.out)
    # provisional file so that evaluate() reads the new values, then the final one with RMS
    write_tuned(out, (Kp2, Ki2), margins, pd, common, fz, inputs, None, p_only)  # read back
    rows = evaluate(out)
    dm = design_delay_margins(ctl.load_tuned_gains(out))
    write_tuned(out, (Kp2, Ki2), margins, pd, common, fz, inputs, rows, p_only, dm)
    print(format_report(rows))
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0
