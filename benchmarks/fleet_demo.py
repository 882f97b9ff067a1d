"""The fleet figure of the documentation: a synthetic fleet, identified on Dask, its drift plot.

Usage: ``python benchmarks/fleet_demo.py [--out DIR] [--from-results DIR]``

Makes ``pam synth-fleet`` (6 actuators x 5 days, seed 0; three of them degrade: a tube
change, a growing leak, rising friction), runs ``pam fleet`` on a 2-worker LocalCluster
into ``DIR`` (default a temporary folder) and writes ``docs/fleet_drift.png``: the three
effect parameters and the valve conductance over time per actuator with their 95 %
intervals, the flagged actuators drawn thick. ``--from-results DIR`` draws the figure from
an existing fleet result folder instead.
"""
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_app.fleet import run_fleet  # noqa: E402
from pam_app.fleet_report import analyze, load_records, summary_plot  # noqa: E402
from pam_app.synth_fleet import synth_fleet  # noqa: E402

FIGURE = Path(__file__).resolve().parents[1] / "docs" / "fleet_drift.png"
PARAMS = ["dead_volume_m3", "leak_C_m3_per_s_pa", "friction_nm", "C_m3_per_s_pa"]


def figure(out):
    records = load_records(out)
    an = analyze(records)
    flagged = {}
    for a, pars in an["trends"].items():
        for p, t in pars.items():
            if t["flagged"]:
                flagged.setdefault(p, set()).add(a)
    FIGURE.parent.mkdir(exist_ok=True)
    summary_plot(records, PARAMS, flagged, FIGURE)
    print(json.dumps({"figure": str(FIGURE), "flagged": {p: sorted(a) for p, a in
                                                          flagged.items()}}, indent=1))


def main():
    if "--from-results" in sys.argv:
        figure(Path(sys.argv[sys.argv.index("--from-results") + 1]))
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv \
            else Path(tmp) / "fleet"
        synth_fleet(Path(tmp) / "synth", 6, 5, seed=0)
        run_fleet(Path(tmp) / "synth" / "manifest.csv", out, workers=2)
        figure(out)


if __name__ == "__main__":
    main()
