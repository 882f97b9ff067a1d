"""Refit of the static force law F(k, p) to isometric force measurements (a force map).

Two laws (:mod:`pam_casadi.force_laws`): the paper's 21-coefficient polynomial, eq. (3),
refitted by linear least squares, and the six-parameter braid law, fitted by bounded
Gauss-Newton (scipy ``trf``) with the exact CasADi Jacobian of the model's own function
(:func:`pam_casadi.muscle.isometric_force`, smooth pull-only floor). Validation holds out
whole rest lengths or whole contractions, each in turn, and scores every law, and the
datasheet surface, per branch (inflate / exhaust) on the held-out points.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from pam_casadi import force as force_mod
from pam_casadi import force_laws, isometric
from pam_casadi.errors import PamError
from pam_casadi.metrics import rmse
from pam_casadi.muscle import isometric_force
from pam_casadi.params import NAMES, SPEC_BY_NAME, ParameterSet, default_parameters
from pam_casadi.results import JsonResult

from ._typing import Columns, FloatArray, IntArray
from .uncertainty import analyze

LAW_LABELS = {"datasheet": "datasheet surface (eq. 3 on FESTO points)",
              "polynomial": "eq. (3) refitted", "braid": "braid law",
              "braid+bladder": "braid law + the bladder's passive elasticity",
              "braid+branch": "braid law + a static branch difference (loading/unloading)"}
#: the braid law's structures a diagnosis compares: name -> extra fitted parameters (the
#: bladder's neo-Hookean stiffness; the settled pressure-driven hysteresis force, +-H)
BRAID_STRUCTURES = {"braid": (), "braid+bladder": ("bladder_stiffness_n",),
                    "braid+branch": ("hysteresis_n",)}
_EXTRA_SCALE = {"bladder_stiffness_n": 30.0, "hysteresis_n": 10.0}
#: upper force limit used with the measured law [N]: FESTO's maximum force of the MAS-20
MEASURED_F_MAX_N = 1500.0
P_BANDS_KPA = [(-50, 150), (150, 300), (300, 450), (450, 700)]
HYSTERESIS_GRID_KPA = (100, 200, 300, 400, 500, 600)


def prepare_for_law(params: ParameterSet, law: str) -> ParameterSet:
    """``params`` set up for a force-map fit of ``law``: that law selected, no force
    scale, upper limit :data:`MEASURED_F_MAX_N` (measured forces exceed 1200 N)."""
    out = params.replace(force_law_braid=float(law.startswith("braid")), force_scale=1.0,
                         force_scale_per_mpa=0.0, F_min_n=0.0,
                         F_max_n=max(params["F_max_n"], MEASURED_F_MAX_N))
    if law == "braid+branch":
        out = out.replace(hysteresis_pressure_driven=1.0)
    return out


def _braid_residual(k: FloatArray, p: FloatArray, l0: FloatArray, f: FloatArray,
                    base: ParameterSet, branch: ArrayLike = 0.0, extra: Sequence[str] = ()
                    ) -> tuple[Callable[[FloatArray], FloatArray],
                               Callable[[FloatArray], FloatArray], FloatArray]:
    """Residual ``F(z) - f`` and its Jacobian over the braid parameters and ``extra``
    (scaled by their start) as two callables of ``z``; ``branch`` per point (+1 inflate,
    -1 exhaust, 0 unknown).

    The model's :func:`~pam_casadi.muscle.isometric_force` of one point and its gradient
    are one small SX Function, mapped over the points and evaluated numerically: building
    the residual of all points as one expression and differentiating it took 1 s for 6,629
    points, the mapped evaluation takes milliseconds.
    """
    names = list(force_laws.BRAID_NAMES) + list(extra)
    z = ca.SX.sym("z", len(names))
    vals = dict(zip(NAMES, base.vector()))
    scale = np.array([abs(base[n]) if abs(base[n]) > 1e-9 else 1.0 for n in names])
    scale[names.index("braid_p_th_pa")] = 5e4
    scale[names.index("braid_l_end_m")] = 0.01
    scale[names.index("braid_K_el_N")] = 1e3
    scale[names.index("braid_g_per_mpa")] = 0.1
    for n in extra:
        scale[names.index(n)] = _EXTRA_SCALE[n]
    for i, n in enumerate(names):
        vals[n] = z[i] * scale[i]
    kk, pp, ll, bb = ca.SX.sym("k"), ca.SX.sym("p"), ca.SX.sym("l"), ca.SX.sym("b")
    force = isometric_force(kk, pp, ll, vals, smooth=True, branch=bb)
    one = ca.Function("f", [kk, pp, ll, bb, z], [force, ca.gradient(force, z)])
    mapped = one.map(len(k))
    args = [ca.DM(np.asarray(v, float)).T
            for v in (k, p, l0, np.broadcast_to(branch, np.shape(k)))]
    cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}

    def evaluate(zv: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = np.asarray(zv, float).tobytes()
        if key not in cache:
            cache.clear()
            fv, gv = mapped(*args, ca.repmat(ca.DM(np.asarray(zv, float)), 1, len(k)))
            cache[key] = (np.array(fv).ravel() - f, np.array(gv).T)
        return cache[key]

    def residual(zv: FloatArray) -> FloatArray:
        return evaluate(zv)[0]

    def jacobian(zv: FloatArray) -> FloatArray:
        return evaluate(zv)[1]

    return residual, jacobian, scale


@dataclass
class LawFit:
    """One fitted law: its parameter set and how it was fitted.

    Attributes
    ----------
    law : str
    params : ParameterSet
    values : dict
        The fitted parameters (braid: the six; polynomial: the 21 coefficients).
    uncertainty : dict or None
        Standard errors and intervals (braid law).
    on_bound : list of str
        Fitted parameters that ended on a bound: a failure of the law's structure.
    time_s : float
    """

    law: str
    params: ParameterSet
    values: dict[str, float]
    uncertainty: dict[str, Any] | None = None
    on_bound: list[str] = field(default_factory=list)
    time_s: float = 0.0


def fit_law(law: str, data: Columns, rows: ArrayLike, start: ParameterSet) -> LawFit:
    """Fit ``law`` ("polynomial", "braid" or a structure of :data:`BRAID_STRUCTURES`) to
    the force-map rows (0-based).

    Parameters
    ----------
    data : dict
        :func:`pam_casadi.data.load_force_map` columns.
    rows : array_like of int
    start : ParameterSet
        Start values and everything fixed.
    """
    t0 = time.perf_counter()
    rows = np.asarray(rows, int)
    k, p = data["contraction"][rows], data["pressure_kpa"][rows]
    l0, f = data["rest_length_m"][rows], data["force_n"][rows]
    base = prepare_for_law(start, law)
    if law == "polynomial":
        fit = force_mod.fit_polynomial(k, p, f)
        vals = dict(zip(force_mod.COEFFICIENT_NAMES, map(float, fit.coefficients)))
        return LawFit(law, base.replace(**vals), vals, None, [], time.perf_counter() - t0)
    if law not in BRAID_STRUCTURES:
        raise PamError(f"unknown force law {law!r}; use one of {list(force_laws.LAWS)}")
    extra = BRAID_STRUCTURES[law]
    names = list(force_laws.BRAID_NAMES) + list(extra)
    rf, jf, scale = _braid_residual(k, p, l0, f, base, branch_signs(data)[rows], extra)
    lo = np.array([SPEC_BY_NAME[n].bounds[0] for n in names]) / scale
    hi = np.array([SPEC_BY_NAME[n].bounds[1] for n in names]) / scale
    z0 = np.array([base[n] / s for n, s in zip(names, scale)])
    for n in extra:  # off by default: start a little inside, so the fit sees a gradient
        z0[names.index(n)] = 0.1
    z0 = np.clip(z0, lo + 1e-6 * (hi - lo), hi - 1e-6 * (hi - lo))
    sol = least_squares(rf, z0, jac=jf, bounds=(lo, hi), method="trf",
                        x_scale=1.0, xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200)
    vals = {n: float(zi * s) for n, zi, s in zip(names, sol.x, scale)}
    r = rf(sol.x)
    unc = analyze(jf(sol.x), r, names, scale, sol.x * scale)
    span = hi - lo
    on_bound = [n for n, zi, a, b, s in zip(names, sol.x, lo, hi, span)
                if min(zi - a, b - zi) < 1e-4 * s]
    return LawFit(law, base.replace(**vals), vals, unc, on_bound, time.perf_counter() - t0)


def datasheet_law() -> ParameterSet:
    """The datasheet surface as the model uses it (eq. 3 fitted to FESTO points, limited)."""
    return prepare_for_law(default_parameters("datasheet"), "polynomial").replace(
        F_max_n=default_parameters("datasheet")["F_max_n"])


def predict(params: ParameterSet, data: Columns, rows: ArrayLike | None = None) -> FloatArray:
    """Model force [N] at the force-map rows (all by default), as ``params`` say."""
    rows = np.arange(len(data["force_n"])) if rows is None else np.asarray(rows, int)
    if rows.size == 0:
        return np.zeros(0)
    return isometric.evaluate(params, data["contraction"][rows], data["pressure_kpa"][rows],
                               data["rest_length_m"][rows], branch=branch_signs(data)[rows])


def branch_signs(data: Columns) -> FloatArray:
    """+1 on the inflate (loading) branch, -1 on the exhaust branch, 0 without a phase."""
    ph = _phases(data)
    return np.where(ph == "inflate", 1.0, np.where(ph == "exhaust", -1.0, 0.0))


def _phases(data: Columns) -> NDArray[Any]:
    """Each point's phase (``inflate``, ``exhaust``, or empty where none is given)."""
    n = len(data["force_n"])
    return data["phase"] if "phase" in data else np.array([""] * n, dtype=object)


def branch_rmse(data: Columns, rows: ArrayLike, pred: FloatArray) -> dict[str, float | None]:
    """RMSE [N] per branch (``inflate``, ``exhaust``; ``all``) over ``rows``."""
    rows = np.asarray(rows, int)
    ph, f = _phases(data)[rows], data["force_n"][rows]
    out: dict[str, float | None] = {"all": rmse(pred, f)}
    for b in ("inflate", "exhaust"):
        s = ph == b
        out[b] = rmse(pred[s], f[s]) if s.any() else None
    return out


def holdout_groups(data: Columns, spec: str | None) -> list[tuple[str, IntArray]]:
    """``(label, held-out rows)`` for a ``--holdout`` spec of a force map.

    ``"length"`` (default): each rest length in turn; ``"contraction"``: each
    (rest length, contraction) configuration with k > 0 in turn; ``"none"``; or a comma
    list of rest lengths in metres (``0.397``), held out together.
    """
    spec = (spec or "length").strip()
    l0, k = data["rest_length_m"], data["contraction"]
    if spec == "none":
        return []
    if spec == "length":
        return [(f"L0 = {x:g} m", np.flatnonzero(l0 == x)) for x in np.unique(l0)]
    if spec == "contraction":
        return [(f"L0 = {a:g} m, k = {100 * b:.2f} %", np.flatnonzero((l0 == a) & (k == b)))
                for a, b in sorted({(a, b) for a, b in zip(l0, k) if b > 0})]
    try:
        vals = [float(t) for t in spec.split(",") if t.strip()]
    except ValueError:
        raise PamError(f"--holdout {spec!r}: for a force map use 'length', 'contraction', "
                       "'none' or rest lengths in m (e.g. 0.397)") from None
    bad = [v for v in vals if not np.any(np.abs(l0 - v) < 1e-9)]
    if bad:
        raise PamError(f"--holdout: rest length(s) {bad} m are not in the force map "
                       f"(it has {', '.join(f'{x:g}' for x in np.unique(l0))})")
    sel = np.flatnonzero(np.any(np.abs(l0[:, None] - np.array(vals)[None, :]) < 1e-9, axis=1))
    return [("L0 = " + ", ".join(f"{v:g}" for v in vals) + " m", sel)]


def hysteresis_table(data: Columns, grid_kpa: Sequence[float] = HYSTERESIS_GRID_KPA
                     ) -> list[dict[str, Any]]:
    """Branch difference ``F_exhaust - F_inflate`` [N] by configuration and pressure.

    Per (rest length, contraction) each branch's force is fitted by a cubic in pressure
    over the pressures it covers; the difference of the two cubics at the pressures of
    ``grid_kpa`` that both branches cover (20 kPa inside their ranges) is the force
    hysteresis at that (k, p). None where a branch does not reach.
    """
    ph = _phases(data)
    out = []
    for a, b in sorted(set(zip(data["rest_length_m"], data["contraction"]))):
        cfg = (data["rest_length_m"] == a) & (data["contraction"] == b)
        row: dict[str, Any] = {"rest_length_m": float(a), "contraction": float(b),
                               "at_kpa": {}}
        curves: dict[str, tuple[FloatArray, float, float]] = {}
        for br in ("inflate", "exhaust"):
            s = cfg & (ph == br)
            if s.sum() >= 8:
                pp, ff = data["pressure_kpa"][s], data["force_n"][s]
                curves[br] = (np.polyfit(pp, ff, 3), pp.min() + 20, pp.max() - 20)
        for g in grid_kpa:
            ok = len(curves) == 2 and all(lo <= g <= hi for _, lo, hi in curves.values())
            row["at_kpa"][str(g)] = (float(np.polyval(curves["exhaust"][0], g)
                                           - np.polyval(curves["inflate"][0], g))
                                     if ok else None)
        out.append(row)
    return out


def failure_table(data: Columns, rows: ArrayLike, preds: Mapping[str, FloatArray]
                  ) -> dict[str, dict[str, float | None]]:
    """RMSE [N] of each law by region: pressure band, contraction band, muscle length."""
    rows = np.asarray(rows, int)
    f, p = data["force_n"][rows], data["pressure_kpa"][rows]
    k, l0 = data["contraction"][rows], data["rest_length_m"][rows]
    regions = {f"p {max(lo, 0)}-{hi} kPa": (p >= lo) & (p < hi) for lo, hi in P_BANDS_KPA}
    regions.update({"k = 0": k == 0, "0 < k < 10 %": (k > 0) & (k < 0.1),
                    "k >= 10 %": k >= 0.1, "short (L0 <= 0.12 m)": l0 <= 0.12,
                    "long (L0 > 0.12 m)": l0 > 0.12})
    return {name: {law: (rmse(pr[s], f[s]) if s.any() else None) for law, pr in preds.items()}
            for name, s in regions.items()}


@dataclass
class ForceMapResult(JsonResult):
    """Outcome of :func:`refit_force_map` (``to_json`` for the parameter file)."""

    fits: dict[str, LawFit]
    folds: list[dict[str, Any]]
    overall: dict[str, dict[str, float | None]]
    hysteresis: list[dict[str, Any]]
    failures: dict[str, dict[str, float | None]]
    n_points: int
    time_s: float
    law: str

    @property
    def params(self) -> ParameterSet:
        """The parameter set of the chosen law's fit to every point."""
        return self.fits[self.law].params

    def to_dict(self) -> dict[str, Any]:
        """The refit in JSON types (each law's values, bounds hit, errors; the folds)."""
        def law_rec(lf: LawFit) -> dict[str, Any]:
            rec: dict[str, Any] = {"values": lf.values, "on_bound": lf.on_bound,
                                   "time_s": lf.time_s}
            if lf.uncertainty:
                rec["std_error"] = {n: u["std_error"]
                                    for n, u in lf.uncertainty["parameters"].items()}
            return rec
        return {"law": self.law, "n_points": self.n_points, "time_s": self.time_s,
                "fits": {k: law_rec(v) for k, v in self.fits.items()},
                "holdout": self.folds, "fit_rmse": self.overall,
                "hysteresis_n": self.hysteresis, "rmse_by_region": self.failures}

    def report(self) -> str:
        """Markdown report (:func:`format_report`)."""
        return format_report(self)


def refit_force_map(data: Columns, start: ParameterSet | None = None,
                    holdout: str | None = "length", law: str = "braid",
                    structures: Sequence[str] = force_laws.LAWS) -> ForceMapResult:
    """Refit both laws to a force map, validate by held-out groups, pick ``law`` for the
    output parameter set.

    Parameters
    ----------
    data : dict
        :func:`pam_casadi.data.load_force_map` columns.
    start : ParameterSet, optional
        Start and fixed values (default the datasheet preset).
    holdout : str
        See :func:`holdout_groups`.
    law : {"braid", "polynomial"}
        The law the returned :attr:`ForceMapResult.params` carry.
    structures : sequence of str
        The laws fitted and validated: ``polynomial``, ``braid`` (the default two) and any
        of :data:`BRAID_STRUCTURES` (the diagnosis adds the bladder and the branch
        difference).
    """
    t0 = time.perf_counter()
    if law not in force_laws.LAWS and law not in BRAID_STRUCTURES:
        raise PamError(f"unknown force law {law!r}; use one of "
                       f"{list(dict.fromkeys(list(force_laws.LAWS) + list(BRAID_STRUCTURES)))}")
    structures = tuple(dict.fromkeys(list(structures) + [law]))
    start = start or default_parameters("datasheet")
    n = len(data["force_n"])
    sheet = datasheet_law()
    folds = []
    for label, held in holdout_groups(data, holdout):
        train = np.setdiff1d(np.arange(n), held)
        if train.size < 30:
            raise PamError(f"holding out {label} leaves {train.size} points to fit")
        rec: dict[str, Any] = {"held_out": label, "n_points": int(held.size),
               "datasheet": branch_rmse(data, held, predict(sheet, data, held))}
        for name in structures:
            lf = fit_law(name, data, train, start)
            rec[name] = branch_rmse(data, held, predict(lf.params, data, held))
            rec[name + "_on_bound"] = lf.on_bound
        rec["ratio_braid"] = {b: (rec["datasheet"][b] / rec["braid"][b]
                                  if rec["braid"][b] else None) for b in ("inflate", "exhaust")}
        folds.append(rec)
    all_rows = np.arange(n)
    fits = {name: fit_law(name, data, all_rows, start) for name in structures}
    preds = {"datasheet": predict(sheet, data)}
    preds.update({name: predict(fits[name].params, data) for name in structures})
    overall = {name: branch_rmse(data, all_rows, pr) for name, pr in preds.items()}
    return ForceMapResult(fits, folds, overall, hysteresis_table(data),
                          failure_table(data, all_rows, preds), n,
                          time.perf_counter() - t0, law)


def _f(x: float | None, fmt: str = "{:.1f}") -> str:
    """A table cell: ``-`` where there is no finite value."""
    return "-" if x is None or not np.isfinite(x) else fmt.format(x)


def _branches(d: Mapping[str, float | None]) -> str:
    """A table cell of a law's inflate / exhaust RMSE."""
    return f"{_f(d['inflate'])} / {_f(d['exhaust'])}"


def format_report(res: ForceMapResult) -> str:
    """Markdown report of a :class:`ForceMapResult`."""
    lines = ["# pam identify --force-map", "",
             f"{res.n_points} plateaus; every law refitted in {res.time_s:.2f} s "
             "(every fold included).", "", "## Held out (RMSE [N] on the held-out points)", ""]
    if res.folds:
        more = [n for n in res.fits if n not in force_laws.LAWS]  # further braid structures
        lines += ["| held out | points | datasheet inflate / exhaust | eq. (3) refitted "
                  "inflate / exhaust | braid law inflate / exhaust | "
                  + "".join(f"{LAW_LABELS[n]} inflate / exhaust | " for n in more)
                  + "braid gain over datasheet |",
                  "| --- " * (6 + len(more)) + "|"]
        cell = _branches
        for r in res.folds:
            g = r["ratio_braid"]
            lines.append(f"| {r['held_out']} | {r['n_points']} | {cell(r['datasheet'])} | "
                         f"{cell(r['polynomial'])} | {cell(r['braid'])} | "
                         + "".join(f"{cell(r[n])} | " for n in more)
                         + f"x{_f(g['inflate'], '{:.2f}')} / x{_f(g['exhaust'], '{:.2f}')} |")
        worst = min(min(v for v in r["ratio_braid"].values() if v) for r in res.folds)
        lines += ["", f"Target: the braid law at least 2x better than the datasheet surface on "
                  f"each branch of every held-out group; worst gain x{worst:.2f} "
                  f"({'met' if worst >= 2 else 'NOT met'})."]
    lines += ["", "## Fitted to all points (RMSE [N])", "",
              "| law | all | inflate | exhaust |", "| --- | --- | --- | --- |"]
    for name, d in res.overall.items():
        lines.append(f"| {LAW_LABELS[name]} | {_f(d['all'])} | {_f(d['inflate'])} | "
                     f"{_f(d['exhaust'])} |")
    for law in [n for n in res.fits if n != "polynomial"]:
        bl = res.fits[law]
        lines += ["", f"{LAW_LABELS[law][0].upper() + LAW_LABELS[law][1:]}, parameters (all "
                  "points):", "", "| parameter | value | std error |", "| --- | --- | --- |"]
        for nme, v in bl.values.items():
            se = bl.uncertainty["parameters"][nme]["std_error"] if bl.uncertainty else None
            lines.append(f"| {nme} | {v:.5g} | {_f(se, '{:.3g}')} |")
    for name, lf in res.fits.items():
        if lf.on_bound:
            lines.append(f"\n**Structure failure**: {name} law parameter(s) "
                         f"{', '.join(lf.on_bound)} on their bounds.")
    cols = ["datasheet"] + list(res.fits)
    lines += ["", "## Where each law fails (RMSE [N], fitted to all points)", "",
              "| region | " + " | ".join(LAW_LABELS[c] for c in cols) + " |",
              "| --- " * (1 + len(cols)) + "|"]
    for region, d in res.failures.items():
        lines.append(f"| {region} | " + " | ".join(_f(d[c]) for c in cols) + " |")
    grid = [str(g) for g in HYSTERESIS_GRID_KPA]
    lines += ["", "## Force hysteresis: F_exhaust - F_inflate [N] at equal pressure", "",
              "Cubic in p per branch and configuration, differenced where both branches "
              "reach; positive: the exhausting muscle pulls harder.", "",
              "| L0 [m] | k [%] | " + " | ".join(f"{g} kPa" for g in grid) + " |",
              "| --- | --- | " + " | ".join("---" for _ in grid) + " |"]
    for r in res.hysteresis:
        lines.append(f"| {r['rest_length_m']:g} | {100 * r['contraction']:.2f} | "
                     + " | ".join(_f(r["at_kpa"][g]) for g in grid) + " |")
    return "\n".join(lines) + "\n"


def force_map_plot(data: Columns, params_by_law: Mapping[str, ParameterSet],
                   path: Path | str, title: str = "measured vs model force") -> Any:
    """Measured vs model force against pressure, one panel per (rest length, contraction),
    both branches (filled: inflate, open: exhaust)."""
    import matplotlib.pyplot as plt

    from pam_casadi import plots
    cfgs = sorted(set(zip(data["rest_length_m"], data["contraction"])))
    ncol = 4
    nrow = int(np.ceil(len(cfgs) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    ph = _phases(data)
    for ax, (a, b) in zip(axes.ravel(), cfgs):
        s = (data["rest_length_m"] == a) & (data["contraction"] == b)
        for br, mk in (("inflate", "o"), ("exhaust", "s")):
            t = s & (ph == br)
            ax.plot(data["pressure_kpa"][t], data["force_n"][t], mk, ms=2,
                    mfc="k" if br == "inflate" else "none", mec="k", alpha=0.4,
                    label=f"measured, {br}")
        pg = np.linspace(0, 640, 65)
        for name, prm in params_by_law.items():
            ax.plot(pg, isometric.evaluate(prm, np.full(pg.size, b), pg, np.full(pg.size, a)),
                    "-", label=LAW_LABELS.get(name, name))
        ax.set_title(f"L0 {100 * a:.1f} cm, k {100 * b:.1f} %", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(cfgs):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6)
    fig.supxlabel("pressure [kPa gauge]")
    fig.supylabel("force [N]")
    fig.suptitle(title)
    return plots._save(fig, path)


def write_measured_law(path: Path | str, data_path: Path | str | None = None
                       ) -> dict[str, Any]:
    """Fit the braid law to a force map (default the built-in ``data/festo20_plateaus.csv``)
    and write the record that the ``measured`` preset reads (``data/force_law_measured.json``)."""
    import json

    from pam_casadi.data import load_force_map
    from pam_casadi.paths import data_file
    src = data_path or data_file("festo20_plateaus.csv")
    data = load_force_map(src)
    lf = fit_law("braid", data, np.arange(len(data["force_n"])), default_parameters("datasheet"))
    assert lf.uncertainty is not None  # a braid-law fit has its uncertainty analysis
    rec = {"source": "data/festo20_plateaus.csv (tests 4 and 8 of every configuration)"
           if data_path is None else str(src),
           "values": {**lf.values, "F_max_n": MEASURED_F_MAX_N},
           "std_error": {n: u["std_error"] for n, u in lf.uncertainty["parameters"].items()},
           "on_bound": lf.on_bound,
           "note": "written by identification.force_map.write_measured_law; the braid law of "
                   "pam_casadi.force_laws fitted to both branches"}
    with open(path, "w") as f:
        f.write(json.dumps(rec, indent=2) + "\n")
    return rec
