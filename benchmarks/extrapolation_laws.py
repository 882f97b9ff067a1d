"""Which force law lets Table 3 extrapolate? The force law alone, at the measured pressures.

Usage: ``python benchmarks/extrapolation_laws.py [--out DIR]`` (default ``bench_out``)

The fidelity target: Table 3 fitted on its ten shortest openings to predict the five longest
within 0.5 deg with the force law measured on real muscles. Here the valve, the volume law
and the air's dynamics are taken out of the question: each row's rest angle is solved from
the model's static torque at the row's *measured* final pressures
(:mod:`identification.static_balance`), so only the force law, the geometry (``k0``, ``r``,
the mounting offset) and the mounting spring ``K_S`` remain, and the geometry and spring are
fitted to the rest angles and ``k2`` of the ten shortest openings. Force laws: the
datasheet surface (eq. (3)), the braid law fitted to all four rest lengths of the rig
(``data/festo20_plateaus.csv``) and to three of them with each held out in turn (all of
them agree with the rig's muscles; the held-out validation of ``pam identify --force-map``).
Each law is also fitted to all fifteen rows, to tell a law that cannot describe the
actuator from one the short openings cannot pin down. With ``--scale-slope`` the law's
pressure-dependent scale ``force_scale_per_mpa`` is free too. With ``--full`` each law is
also given to the full fit (``pam identify --holdout 11-15``: valve, volume and pressures
fitted and predicted, the default free set with the law's scale), to check that what the
balance shows holds where the pressures are the model's.

Prints the tables (markdown) and writes ``extrapolation_laws.png``: the plant's rest angles
and each law's, fitted on the ten shortest openings.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from identification import static_balance as sb  # noqa: E402
from pam_casadi.data import load_force_map, load_steady_table  # noqa: E402
from pam_casadi.params import default_parameters  # noqa: E402
from pam_casadi.paths import data_file  # noqa: E402

TRAIN, TEST, ALL = np.arange(10), np.arange(10, 15), np.arange(15)
#: The fidelity target for k2 on the five longest openings [%].
K2_TARGET = 0.2


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_out")
    ap.add_argument("--scale-slope", action="store_true",
                    help="free force_scale_per_mpa too")
    ap.add_argument("--full", action="store_true",
                    help="also each law's full fit (pam identify --holdout 11-15, the "
                         "default free set, one start): pressures predicted, not given")
    args = ap.parse_args(argv)
    free = sb.GEOMETRY_FREE + (("force_scale_per_mpa",) if args.scale_slope else ())
    table = load_steady_table(data_file("table3_measured.csv"))
    fmap = load_force_map(data_file("festo20_plateaus.csv"))
    t0 = time.perf_counter()
    laws = [("datasheet surface (eq. (3))", default_parameters())] + sb.law_family(fmap)
    extrap = [sb.fit_balance(p, table, TRAIN, TEST, free, label) for label, p in laws]
    every = [sb.fit_balance(p, table, ALL, ALL, free, label) for label, p in laws]
    print(f"free: {', '.join(free)}; {time.perf_counter() - t0:.1f} s\n")
    print("| force law | rows 1-10 fitted: theta [deg] / k2 [%] | rows 11-15 predicted: "
          "theta / k2 | K_S [N] | all 15 rows fitted: theta / k2 | on a bound |")
    print("| --- | --- | --- | --- | --- | --- |")
    for a, b in zip(extrap, every):
        bound = sorted(set(a.on_bound) | {n + " (all rows)" for n in b.on_bound})
        print(f"| {a.label} | {a.train_rmse['theta_final_deg']:.2f} / "
              f"{a.train_rmse['k2_final_percent']:.2f} | {a.test_rmse['theta_final_deg']:.2f}"
              f" / {a.test_rmse['k2_final_percent']:.2f} | {a.values['K_S_N']:.0f} | "
              f"{b.train_rmse['theta_final_deg']:.2f} / {b.train_rmse['k2_final_percent']:.2f}"
              f" | {', '.join(bound) or '-'} |")
    print("\nRest angle of the five longest openings [deg], fitted on the ten shortest:\n")
    print("| force law | " + " | ".join(f"row {i + 1}" for i in TEST) + " |")
    print("| --- |" + " --- |" * TEST.size)
    print("| plant (Table 3) | " + " | ".join(f"{v:.2f}" for v in
                                            table["theta_final_deg"][TEST]) + " |")
    for a in extrap:
        print(f"| {a.label} | " + " | ".join("no rest" if np.isnan(v) else f"{v:.2f}"
                                             for v in a.theta_deg[TEST]) + " |")
    print("\nTorque each law leaves at the plant's own rest state (measured angle and "
          "pressures) [N m], fitted on the ten shortest openings (negative: the law's muscle "
          "1 out-pulls muscle 2):\n")
    print("| force law | " + " | ".join(f"row {i + 1}" for i in TEST) + " |")
    print("| --- |" + " --- |" * TEST.size)
    for a in extrap:
        print(f"| {a.label} | " + " | ".join(f"{v:.2f}" for v in
                                             sb.torque_left(a.params, table, TEST)) + " |")
    spread = np.nanmax([a.theta_deg[TEST] for a in extrap], axis=0) \
        - np.nanmin([a.theta_deg[TEST] for a in extrap], axis=0)
    print("\nSpread of the laws' predictions [deg]: "
          + ", ".join(f"row {i + 1} {s:.2f}" for i, s in zip(TEST, spread)))
    _k2_floor(table)
    if args.full:
        _full_fits(laws)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / ("extrapolation_laws" + ("_slope" if args.scale_slope else "") + ".png")
    _plot(table, extrap, path)
    print(f"\nwrote {path}")


def _k2_floor(table):
    """Every model's ``k2`` is linear in its angle (``k2 = k0 + dk0 + r theta / l0``): the
    line through the plant's own (theta, k2) of rows 1-10, at the plant's angles of rows
    11-15, is the best any model with the right angles can do."""
    th = np.radians(table["theta_final_deg"])
    a = np.c_[np.ones(th.size), th]
    c = np.linalg.lstsq(a[TRAIN], table["k2_final_percent"][TRAIN], rcond=None)[0]
    miss = a @ c - table["k2_final_percent"]
    fit, pred = (float(np.sqrt(np.mean(miss[rows] ** 2))) for rows in (TRAIN, TEST))
    room = np.sqrt(max(K2_TARGET ** 2 - pred ** 2, 0.0)) / np.radians(c[1])
    l0 = default_parameters()["l0_m"]
    print(f"\nk2 against the plant's own angle: k2 = {c[0]:.2f} % + {c[1]:.2f} %/rad theta "
          f"(r = {c[1] / 100 * l0 * 1e3:.1f} mm at l0 = {l0:g} m) fits rows 1-10 to "
          f"{fit:.3f} % and, at the plant's angles, predicts rows 11-15 to {pred:.3f} %: "
          f"the {K2_TARGET} % target leaves the angle {room:.2f} deg RMSE (added in quadrature).")


def _full_fits(laws):
    """Each law's full model fitted to rows 1-10 (``pam identify --holdout 11-15``)."""
    from pam_app.identify import identify
    print("\nFull model (`pam identify --holdout 11-15`, default free set, one start), "
          "rows 11-15 predicted (RMSE):\n")
    print("| force law | theta [deg] | k2 [%] | p1 [kPa] | p2 [kPa] | rows without a rest "
          "state | on a bound |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for label, p in laws:
        _, rec = identify(p, steady=data_file("table3_measured.csv"), holdout="11-15",
                          n_starts=1, echo=lambda *a: None)
        h = rec["scores"]["steady"]["holdout"]
        m = h["model"]
        bound = ", ".join(f"{b['parameter']} ({b['bound']:g})" for b in rec["on_bound"])
        print(f"| {label} | {f(m['theta_final_deg'])} | {f(m['k2_final_percent'])} | "
              f"{f(m['p1_final_kpa'])} | {f(m['p2_final_kpa'])} | "
              f"{', '.join(map(str, h['not_predicted'])) or '-'} | {bound or '-'} |")


def _plot(table, fits, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = table["t_open_s"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.axvspan(t[TEST[0]] - 0.05, t[-1] + 0.05, color="0.9", label="predicted rows")
    ax.plot(t, table["theta_final_deg"], "ko", label="plant (Table 3)")
    for f in fits:
        ax.plot(t, f.theta_deg, "-", label=f.label)
    ax.set_xlabel("t_open_s [s]")
    ax.set_ylabel("theta_final_deg [deg]")
    ax.set_title("Rest angle at the measured pressures, fitted on the ten shortest openings")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
