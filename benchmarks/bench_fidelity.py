"""Benchmarks of the measured-muscle fits (not timed tests): one force-map refit of all shared
points and one pulse refit, each timed, with their fit figures.

    python3 benchmarks/bench_fidelity.py [--shared ../shared/data/festo20_isometric]
"""
import argparse
import time
from pathlib import Path

import numpy as np

from identification.force_map import fit_law
from identification.pulses import fit_pulses, usable_rows
from pam_casadi import default_parameters
from pam_casadi.data import load_force_map, load_pulses
from pam_casadi.paths import data_file


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared"
                                            / "data" / "festo20_isometric"))
    a = ap.parse_args()
    folder = Path(a.shared)
    plateaus = folder / "plateaus.csv" if (folder / "plateaus.csv").exists() \
        else data_file("festo20_plateaus.csv")
    pulses = folder / "pulses.csv" if (folder / "pulses.csv").exists() \
        else data_file("festo20_pulses.csv")
    start = default_parameters("datasheet")
    fm = load_force_map(plateaus)
    rows = np.arange(len(fm["force_n"]))
    fit_law("braid", fm, rows[:50], start)  # warm-up (CasADi's first call)
    for law in ("polynomial", "braid"):
        t0 = time.perf_counter()
        fit_law(law, fm, rows, start)
        dt = time.perf_counter() - t0
        print(f"force-map refit, {law:10s}: {len(rows)} points ({plateaus}) {dt:.3f} s "
              f"(target < 1 s: {'met' if dt < 1 else 'NOT met'})")
    pu = load_pulses(pulses)
    pr = usable_rows(pu)
    for law, form in (("geometric+dead", "iso6358-1"), ("reference+dead", "iso6358-2")):
        t0 = time.perf_counter()
        pf = fit_pulses(pu, pr, law, start, form)
        dt = time.perf_counter() - t0
        print(f"pulse refit, {law}, {form}: {len(pr)} pulses ({pulses}) {dt:.3f} s, RMSE "
              f"{pf.rmse_kpa:.2f} kPa (target < 1 s: {'met' if dt < 1 else 'NOT met'})")


if __name__ == "__main__":
    main()
