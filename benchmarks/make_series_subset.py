"""Write ``data/festo20_series.csv``: the inflation phases of the raw pressure series of
``shared/data/festo20_isometric/timeseries.csv`` (tests 5 and 8, unkinked and one kinked
configuration per rest length), in the pulse-series format ``pam identify --series`` reads;
and ``data/festo20_timeseries.csv``: whole tests (inflation and exhaust) of the unkinked
muscles of the shortest and the longest rest length in the rig's own raw format (the
valve commands sampled on the grid), thinned as below but every row where a command is
open, and the row after, kept.

Usage: ``python3 benchmarks/make_series_subset.py [--shared DIR] [--out CSV] [--raw-out CSV]``

What is kept: the inflation phase, to 0.44 s after its last inlet command (the rebuilt
outlet commands can be late: in some tests the first exhaust drop comes ~0.47 s after
the last inlet command, before its outlet command); around
each inlet command, the 200 Hz samples from the command to 50 ms after it, elsewhere every
8th (40 ms), values unchanged. ``pulse_ms`` is the inlet opening commanded at that row's
time (0 where none starts): the rows where ``inlet_cmd`` rises, with the opening of the
test's protocol (the source README's table: tests 1-6 10 ms, 7-10 5 ms), since a 200 Hz
grid cannot give a 5 or 10 ms opening exactly.
"""
import argparse
import csv
from pathlib import Path

import numpy as np

PULSE_MS = {t: (10.0 if t <= 6 else 5.0) for t in range(1, 11)}
KEEP_AFTER_S = 0.05
END_AFTER_LAST_S = 0.44
THIN = 8


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--shared", default=str(root.parent / "shared" / "data" / "festo20_isometric"))
    ap.add_argument("--out", default=str(root / "data" / "festo20_series.csv"))
    ap.add_argument("--raw-out", default=str(root / "data" / "festo20_timeseries.csv"))
    a = ap.parse_args(argv)
    with open(Path(a.shared) / "timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    series = {}
    for r in rows:
        series.setdefault((r["rest_length_m"], r["contraction"], r["test"]), []).append(r)
    out = [["rest_length_m", "contraction", "test", "t_s", "pulse_ms", "pressure_kpa"]]
    for (l0, k, test), rs in series.items():
        t = np.array([float(r["t_s"]) for r in rs])
        inlet = np.array([float(r["inlet_cmd"]) for r in rs])
        outlet = np.array([float(r["outlet_cmd"]) for r in rs])
        end = int(np.flatnonzero(outlet > 0)[0]) if (outlet > 0).any() else len(rs)
        starts = [i for i in range(end) if inlet[i] > 0 and (i == 0 or inlet[i - 1] == 0)]
        end = min(end, int(np.searchsorted(t, t[starts[-1]] + END_AFTER_LAST_S)))
        near = np.zeros(end, bool)
        for i in starts:
            near[i:np.searchsorted(t, t[i] + KEEP_AFTER_S + 1e-9)] = True
        keep = near | (np.arange(end) % THIN == 0)
        for i in np.flatnonzero(keep):
            pm = PULSE_MS[int(test)] if i in starts else 0.0
            out.append([l0, k, test, f"{t[i]:.3f}", f"{pm:g}", rs[i]["pressure_kpa"]])
    with open(a.out, "w", newline="") as f:
        csv.writer(f).writerows(out)
    print(f"wrote {a.out}: {len(out) - 1} rows, {len(series)} series")
    _write_raw(series, a.raw_out)


RAW_COLUMNS = ["rest_length_m", "contraction", "test", "t_s", "inlet_cmd", "outlet_cmd",
               "pressure_kpa"]


def _write_raw(series, path):
    """Whole unkinked tests of the shortest and longest muscle, raw format, thinned."""
    lengths = sorted({k[0] for k in series}, key=float)
    out = [RAW_COLUMNS]
    for (l0, k, _), rs in series.items():
        if float(k) != 0.0 or l0 not in (lengths[0], lengths[-1]):
            continue
        t = np.array([float(r["t_s"]) for r in rs])
        cmd = np.array([float(r["inlet_cmd"]) + float(r["outlet_cmd"]) for r in rs]) > 0
        near = np.zeros(len(rs), bool)
        for i in np.flatnonzero(cmd & ~np.r_[False, cmd[:-1]]):
            near[i:np.searchsorted(t, t[i] + KEEP_AFTER_S + 1e-9)] = True
        keep = near | cmd | np.r_[False, cmd[:-1]] | (np.arange(len(rs)) % THIN == 0)
        out += [[rs[i][c] for c in RAW_COLUMNS] for i in np.flatnonzero(keep)]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(out)
    print(f"wrote {path}: {len(out) - 1} rows")


if __name__ == "__main__":
    main()
