"""What ``make run`` runs: the default scenario and the paper's protocol.

    .venv/bin/python tools/run_main.py [--jobs 2] [--out out]

1. ``fmus/ExoSystem.ssp`` is (re)built from ``fmus/*.fmu`` when it is missing or older than
   one of them (``python -m cosim.exo.system build``);
2. ``python cosim/run.py default --out out/default``: results.csv, metrics.json, plots.png;
3. ``python cosim/run.py paper --out out/paper``: report.md with Tables 4, 5, 7, 8 and our
   Figs. 7-12, the cases in a pool of ``--jobs`` processes (both cores by default);
4. ``python cosim/sweep.py robustness --out out/paper/robustness``: the load x frequency map
   (PD with the tuned gains of the nearest of the paper's cases, against the fixed fuzzy PD),
   appended to report.md with its heatmaps (``--no-map`` skips it);
5. ``python interop/any_master.py``: the shipped system in our master (both orders), libcosim,
   FMPy's simulate_ssp and behind the UDP bridge with a board one step late, appended to
   report.md (``--no-masters`` skips it);
6. ``python cosim/run.py faults --short --out out/faults``: the fault campaign in 1 s runs
   (faults.csv, report.md, a figure per fault; ``--no-faults`` skips it).

It writes under ``--out`` only: the tracked tree (README.md) is left as it is. The README's
computed blocks (the paper's verdict sentences, the short campaign's table) are written from
these outputs by ``make readme`` (``tools/update_readme.py``), on purpose.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cosim import startup

startup.guard(__name__, "run_main.py")   # a Ctrl-C while importing: one line, 130
from cosim.exo import system as ssp
from cosim.core.errors import CosimError

ROOT = Path(__file__).resolve().parents[1]


def ensure_ssp(path: Path = ssp.DEFAULT_SSP) -> Path:
    """Rebuild the SSP when it is missing or older than an FMU it is built from."""
    fmus = [ROOT / "fmus" / name for name in ssp.COMPONENTS.values()]
    missing = [f for f in fmus if not f.exists()]
    if missing:
        raise CosimError(f"{', '.join(str(f.relative_to(ROOT)) for f in missing)} not built; "
                         "run 'make fmus' first")
    if not path.exists() or path.stat().st_mtime < max(f.stat().st_mtime for f in fmus):
        ssp.build(path)
        print(f"built {path.relative_to(ROOT)}")
    return path


def append_map(paper_dir: Path, jobs: int) -> int:
    """Run the robustness sweep into ``paper_dir/robustness`` and append its summary to the
    paper report (headings one level down, heatmaps linked)."""
    from cosim.studies import sweep
    try:
        report = sweep.run_sweep(sweep.load_spec("robustness"), paper_dir / "robustness",
                                 workers=jobs, command=f"cd {ROOT} && exo-cosim sweep "
                                 f"robustness --out {paper_dir / 'robustness'}")
    except CosimError as err:
        print(f"run_main: error: robustness map: {err}", file=sys.stderr)
        return 2
    summary = (paper_dir / "robustness" / "summary.md").read_text()
    body = "\n".join(("#" + line) if line.startswith("#") else line
                     for line in summary.splitlines())
    images = "".join(f"\n![{name}](robustness/{name})\n" for name in
                     ("heatmap_position.png", "heatmap_torque.png")
                     if (paper_dir / "robustness" / name).exists())
    with open(paper_dir / "report.md", "a") as fh:
        fh.write("\n\n## Beyond the paper: the load x frequency map\n\n"
                 "The paper tests three loads and three speeds; this is the whole map. The "
                 "PD uses the gains re-tuned for the nearest of the paper's cases (its gains "
                 "column says which), the fuzzy PD its fixed gains. Re-tuning the PD for every "
                 "cell, and tuning the fuzzy gains over the map: see docs/USAGE.md, \"Robustness "
                 "map and tuning at scale\".\n" + images + "\n" + body + "\n")
    print(f"robustness map: {len(report.rows)} runs ({report.failed} failed) in "
          f"{report.wall_time_s:.1f} s, appended to {paper_dir / 'report.md'}")
    return 0


def append_masters(paper_dir: Path) -> int:
    """Run interop/any_master.py's table and append it to the paper report."""
    from interop import any_master
    try:
        text = any_master.markdown(any_master.table())
    except RuntimeError as err:
        print(f"run_main: error: every master: {err}", file=sys.stderr)
        return 1
    with open(paper_dir / "report.md", "a") as fh:
        fh.write("\n\n## Beyond the paper: the same system in every master\n\n"
                 "`fmus/ExoSystem.ssp` unchanged (fuzzy PD, A = π/3, 1/3 Hz, 3 s at 1 ms) in our "
                 "master in both exchange orders, in DNV's libcosim, in FMPy's `simulate_ssp` "
                 "and through the UDP bridge to a board that answers one step late "
                 "(`hil/peer.py --latency-steps 1`). Computed by `python interop/any_master.py`."
                 "\n\n" + text + "\n")
    print(f"every master: appended to {paper_dir / 'report.md'}")
    return 0


def fault_campaign(out: Path, jobs: int) -> int:
    """The short fault campaign (its table goes into README.md by ``make readme``)."""
    from cosim.cli import run as cli
    start = time.perf_counter()
    status = cli.main(["faults", "--short", "--out", str(out), "--jobs", str(jobs)])
    if status == 0:
        print(f"fault campaign (short): {time.perf_counter() - start:.1f} s")
    return status


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="processes for the paper's cases")
    parser.add_argument("--out", default=str(ROOT / "out"), help="output root")
    parser.add_argument("--no-map", action="store_true", help="skip the robustness map")
    parser.add_argument("--no-masters", action="store_true",
                        help="skip the table of the system in every master")
    parser.add_argument("--no-faults", action="store_true",
                        help="skip the short fault campaign")
    args = parser.parse_args(argv)
    from cosim.cli import run as cli          # what python cosim/run.py runs
    try:
        ensure_ssp()
    except CosimError as err:
        print(f"run_main: error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    start = time.perf_counter()
    status = cli.main(["default", "--out", str(out / "default")])
    if status != 0:
        return status
    status = cli.main(["paper", "--out", str(out / "paper"), "--jobs", str(args.jobs)])
    if status == 0 and not args.no_map:
        status = append_map(out / "paper", args.jobs)
    if status == 0 and not args.no_masters:
        status = append_masters(out / "paper")
    if status == 0 and not args.no_faults:
        status = fault_campaign(out / "faults", args.jobs)
    if status == 0:
        print(f"make run: done in {time.perf_counter() - start:.1f} s; see "
              f"{(out / 'paper' / 'report.md')}; 'make readme' writes the computed blocks of "
              "README.md from these outputs")
    return status


if __name__ == "__main__":
    sys.exit(startup.run(main))
