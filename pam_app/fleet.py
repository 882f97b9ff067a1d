"""``pam fleet``: refit or diagnose every actuator-day of a manifest, as Dask tasks.

A manifest (CSV, columns ``actuator,date,data[,params]``) lists one day's log per row: a
trace CSV or steady-state table (``data``) and optionally the actuator's own parameter file
(``params``: the start and every fixed value of its fit; default the built-in set).
Relative paths are relative to the manifest's folder.

Each row is one task on a Dask ``distributed`` cluster (a :class:`~distributed.LocalCluster`
sized to the machine, or an existing scheduler): ``identify`` (a refit of the fleet's free
set, :func:`identification.identify`) or ``diagnose`` (the full
:func:`identification.diagnosis.diagnose`). The client reads each row's files, sends their
bytes with the task (the workers need no shared file system) and writes the task's result
file ``DIR/results/ACTUATOR__DATE.json`` atomically as soon as it comes back. Each result
records the content hash of its inputs (data bytes, the parameter set: its file or the
built-in set, job, free set, and :func:`code_version`: the code, the built-in data files and
the versions of the package, CasADi, NumPy and SciPy): a rerun skips every row whose result
is ``ok`` with the same hash, so an interrupted run loses only the tasks in flight. A task
that fails becomes a ``failed`` result with its error; the others go on.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import logging
import os
import re
import tempfile
import time
import traceback
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pam_casadi import paths
from pam_casadi.data import read_columns
from pam_casadi.errors import DataError, PamError
from pam_casadi.io import write_text_safely
from pam_casadi.progress import progress, shows_bar

from ._types import Echo, Record

if TYPE_CHECKING:
    from dask.distributed import Client, LocalCluster

    from pam_casadi.experiment import Experiment
    from pam_casadi.params import ParameterSet

#: A task of one manifest row (what :func:`run_task` gets on a worker).
Task = Record

_log = logging.getLogger(__name__)

#: Manifest columns (``params`` optional).
MANIFEST_COLUMNS = ["actuator", "date", "data"]
MANIFEST_OPTIONAL = ["params"]
JOBS = ("identify", "diagnose")
#: The fleet's default free set on traces: the baseline of a diagnosis (R, k0, C, K_S) and
#: the three effects that degrade an actuator in service (dead volume after a tube change,
#: joint friction, leakage), so their drift is measured, not absorbed by the others.
FLEET_FREE = {"traces": ["R_m2s", "k0", "C_m3_per_s_pa", "K_S_N", "dead_volume_m3",
                         "friction_nm", "leak_C_m3_per_s_pa"],
              # a steady table cannot show friction, leakage or damping
              "steady": ["k0", "C_m3_per_s_pa", "K_S_N", "dead_volume_m3"]}
#: Fit every DECIMATE-th trace sample (10 ms at 1 ms data; 5 ms data: every other).
DECIMATE_TO_S = 0.01
RESULT_VERSION = 1


@dataclass(frozen=True)
class FleetRow:
    """One manifest row (``line``: 1-based data row, header = row 0)."""

    actuator: str
    date: datetime.date
    data: Path
    params: Path | None = None
    line: int = 0

    @property
    def key(self) -> str:
        return f"{_safe(self.actuator)}__{self.date.isoformat()}"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def load_manifest(path: Path | str) -> list[FleetRow]:
    """Read and check a fleet manifest.

    Returns
    -------
    list of FleetRow

    Raises
    ------
    DataError
        Naming the manifest, the row and the column: missing or unknown columns, empty
        actuator, a date not ``YYYY-MM-DD``, a data or params file that does not exist, an
        actuator and date listed twice, actuator names that clash once made file-safe.
    """
    path = Path(path)
    names = MANIFEST_COLUMNS + MANIFEST_OPTIONAL
    table = read_columns(path, MANIFEST_COLUMNS, MANIFEST_OPTIONAL, text_columns=names)
    header = [c for c in names if c in table]
    rows = [[table[c][i] for c in header] for i in range(len(table["actuator"]))]
    base = path.resolve().parent
    out: list[FleetRow] = []
    seen: dict[tuple[str, datetime.date], int] = {}
    keys: dict[str, str] = {}
    for i, r in enumerate(rows, start=1):
        cell = dict(zip(header, r))
        if not cell["actuator"]:
            raise DataError(path, "actuator is empty", row=i, column="actuator")
        try:
            date = datetime.date.fromisoformat(cell["date"])
        except ValueError:
            raise DataError(path, f"'{cell['date']}' is not a date YYYY-MM-DD", row=i,
                            column="date") from None
        files: dict[str, Path | None] = {}
        for col in ("data", "params"):
            v = cell.get(col, "")
            if not v:
                if col == "data":
                    raise DataError(path, "data file is empty", row=i, column="data")
                files[col] = None
                continue
            p = Path(v) if Path(v).is_absolute() else base / v
            if not p.is_file():
                raise DataError(path, f"{col} file {v} not found (relative paths are relative "
                                f"to the manifest's folder)", row=i, column=col)
            files[col] = p
        k = (cell["actuator"], date)
        if k in seen:
            raise DataError(path, f"actuator {k[0]} on {date} is listed twice (rows "
                            f"{seen[k]} and {i})", row=i, column="date")
        seen[k] = i
        data = files["data"]
        assert data is not None  # an empty data cell is refused above
        row = FleetRow(cell["actuator"], date, data, files["params"], i)
        if keys.get(_safe(row.actuator), row.actuator) != row.actuator:
            raise DataError(path, f"actuator names '{keys[_safe(row.actuator)]}' and "
                            f"'{row.actuator}' give the same result file name", row=i,
                            column="actuator")
        keys[_safe(row.actuator)] = row.actuator
        out.append(row)
    return out


# -- hashing and skipping ---------------------------------------------------------------------
#: the libraries whose versions change a result (with the package's own version)
CACHE_DEPENDENCIES = ("casadi", "numpy", "scipy")


def environment_versions() -> dict[str, str]:
    """Versions that change a result: the package's and :data:`CACHE_DEPENDENCIES`'.

    Returns
    -------
    dict
        ``{"pam-casadi": ..., "casadi": ..., "numpy": ..., "scipy": ...}``.
    """
    import importlib

    import pam_casadi
    out = {"pam-casadi": pam_casadi.__version__}
    for name in CACHE_DEPENDENCIES:
        out[name] = str(getattr(importlib.import_module(name), "__version__", "unknown"))
    return out


def code_version() -> str:
    """Content hash of everything besides a row's own files that changes its result.

    The code that computes it (the model package, identification and this module; the
    report and CLI do not count), every built-in data file (the tables, ``calibration.json``
    and ``force_law_measured.json``, from which the default parameter sets are built), and
    :func:`environment_versions`. A change in any of them redoes every row.

    Returns
    -------
    str
        16 hexadecimal digits.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = [f for pkg in ("pam_casadi", "identification") for f in (root / pkg).rglob("*.py")]
    for f in sorted(files) + [Path(__file__).resolve()]:
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    folder = paths.data_dir()
    for name in paths.data_files():
        h.update(f"data/{name}".encode())
        h.update(hashlib.sha256((folder / name).read_bytes()).digest())
    h.update(json.dumps(environment_versions(), sort_keys=True).encode())
    return h.hexdigest()[:16]


def input_hash(data_bytes: bytes, params_bytes: bytes | None, job: str, free: Sequence[str] | None,
               version: str) -> str:
    """Content hash of one task's inputs.

    Parameters
    ----------
    data_bytes : bytes
        The data file.
    params_bytes : bytes or None
        The parameter set the task starts from: its file, or the built-in set's JSON.
    job : str
    free : list of str or None
        The free set.
    version : str
        :func:`code_version`.

    Returns
    -------
    str
    """
    h = hashlib.sha256()
    for part in (data_bytes, params_bytes or b"", job.encode(),
                 ",".join(free or []).encode(), version.encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def result_path(out: Path | str, row: FleetRow) -> Path:
    return Path(out) / "results" / f"{row.key}.json"


def read_result(path: Path | str) -> Record | None:
    """A stored result record, or None if missing or unreadable (then it is redone)."""
    try:
        rec = json.loads(Path(path).read_text())
        return rec if isinstance(rec, dict) and "status" in rec else None
    except (OSError, ValueError):
        return None


def plan(rows: Sequence[FleetRow], out: Path | str, job: str, free: Sequence[str] | None,
         version: str | None = None
         ) -> tuple[list[tuple[FleetRow, Task]], list[tuple[FleetRow, Task]]]:
    """Tasks to run and rows already done: ``(todo, done)``, each a list of
    ``(row, task dict)``; a row is done when its result is ``ok`` with the same hash."""
    from pam_casadi.params import default_parameters
    version = version or code_version()
    builtin = default_parameters().to_json().encode()  # what a row without params starts from
    todo, done = [], []
    for row in rows:
        data = row.data.read_bytes()
        params = row.params.read_bytes() if row.params else None
        h = input_hash(data, params if params is not None else builtin, job, free, version)
        task = {"actuator": row.actuator, "date": row.date.isoformat(), "row": row.line,
                "job": job, "free": list(free) if free else None, "hash": h,
                "data_name": str(row.data), "data": data,
                "params_name": str(row.params) if row.params else None, "params": params,
                "code_version": version}
        old = read_result(result_path(out, row))
        if old and old.get("status") == "ok" and old.get("hash") == h:
            done.append((row, task))
        else:
            todo.append((row, task))
    return todo, done


# -- one task (runs on a worker) ----------------------------------------------------------------
def _record(task: Task, status: str, **extra: Any) -> Record:
    return {"version": RESULT_VERSION, "actuator": task["actuator"], "date": task["date"],
            "row": task["row"], "job": task["job"], "status": status, "hash": task["hash"],
            "code_version": task["code_version"], "data": task["data_name"],
            "params_file": task["params_name"], **extra}


def _load_inputs(task: Task, folder: Path | str) -> tuple[str, Any, ParameterSet]:
    """The task's data and parameters from its bytes (errors name the original files)."""
    from pam_app.diagnose import data_kind
    from pam_casadi.data import load_steady_table, load_traces
    from pam_casadi.experiment import experiments_from_traces
    from pam_casadi.params import default_parameters, load_parameters
    local = Path(folder) / Path(task["data_name"]).name
    local.write_bytes(task["data"])
    try:
        kind = data_kind(local)
        data: list[Experiment] | dict[str, Any]
        if kind == "traces":
            data = experiments_from_traces(load_traces(local))
        else:
            data = load_steady_table(local, allow_missing=True)
        params = default_parameters()
        if task["params"] is not None:
            pl = Path(folder) / ("params_" + Path(task["params_name"]).name)
            pl.write_bytes(task["params"])
            try:
                params = load_parameters(pl)
            except DataError as e:
                raise PamError(str(e).replace(str(pl), task["params_name"])) from None
    except DataError as e:
        raise PamError(str(e).replace(str(local), task["data_name"])) from None
    return kind, data, params


def _param_table(uncertainty: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per parameter of a fit's uncertainty record: value, and where determined its standard
    error and 95 % interval."""
    out: dict[str, dict[str, Any]] = {}
    for name, u in uncertainty.items():
        det, ci = bool(u["determined"]), u["ci95"]
        out[name] = {"value": u["value"], "std_error": u["std_error"] if det else None,
                     "ci95": list(ci) if det and ci is not None else None, "determined": det}
    return out


def _identify(kind: str, data: Any, params: ParameterSet, free: Sequence[str] | None,
              decimate: int) -> dict[str, Any]:
    from identification import FitSettings, IdentifySettings, identify
    from identification.diagnosis.cases import default_trace_holdout
    from identification.problem import FORCE_CORRECTION
    from pam_casadi.model import ActuatorModel
    free = list(free) if free else FLEET_FREE[kind]
    poly = "correction" if set(free) & set(FORCE_CORRECTION) else "none"
    settings = IdentifySettings(FitSettings(n_starts=1, tol=1e-8, max_nfev=100), poly,
                                decimate=decimate)
    model = ActuatorModel(params)
    if kind == "traces":
        hold = default_trace_holdout([e.name for e in data])
        res = identify(model, data, free, settings, holdout=hold, log_level=logging.DEBUG)
    else:
        n = len(data["t_open_s"])
        res = identify(model, (), free, settings, steady=data,
                       holdout_rows=list(range(1, n, 2)), log_level=logging.DEBUG)
    fit = res.fit
    return {"verdict": "", "free": res.free,
            "parameters": _param_table(res.fit.uncertainty["parameters"]),
            "holdout_rmse": res.holdout_rmse(kind) or {},
            "effects": _effect_sizes(res.params, res.free),
            "fit": {"cost": fit.cost, "nfev": fit.nfev, "status": fit.status,
                    "converged": fit.status != 0, "time_s": fit.time_s}}


#: what the hysteresis states follow for each of the two hysteresis effects
_HYSTERESIS_DRIVER = {"hysteresis": 0.0, "force_hysteresis": 1.0}


def _effect_sizes(params: ParameterSet, names: Sequence[str]) -> dict[str, float]:
    """Key magnitude (each effect's first value, in its units) of every effect whose first
    parameter was fitted (``names``).

    Effects that share a first parameter (``coulomb_friction`` / ``stribeck_friction``,
    ``hysteresis`` / ``force_hysteresis``) are told apart: the hysteresis by what drives
    its states (``hysteresis_pressure_driven``), the friction by which of the effects has
    the most of its parameters fitted (ties: the one with fewer parameters).
    """
    from pam_casadi.effects import EFFECTS
    by_first: dict[str, Any] = {}
    for e in EFFECTS.values():
        if e.params[0] not in names:
            continue
        if e.name in _HYSTERESIS_DRIVER and (
                params["hysteresis_pressure_driven"] != _HYSTERESIS_DRIVER[e.name]):
            continue
        fitted = sum(p in names for p in e.params)
        best = by_first.get(e.params[0])
        if best is None or (fitted, -len(e.params)) > (
                sum(p in names for p in best.params), -len(best.params)):
            by_first[e.params[0]] = e
    out = {}
    for e in by_first.values():
        factor = e.to_si[0] if isinstance(e.to_si, tuple) else e.to_si
        out[e.name] = float(params[e.params[0]]) / factor
    return out


def _diagnose(kind: str, data: Any, params: ParameterSet, free: Sequence[str] | None,
              decimate: int) -> dict[str, Any]:
    from identification.diagnosis import DiagnosisSettings, diagnose
    from pam_casadi.model import ActuatorModel
    settings = DiagnosisSettings(free=list(free) if free else None, jobs=1)
    arg = {"experiments": data} if kind == "traces" else {"steady": data}
    rep = diagnose(ActuatorModel(params), settings=settings, log_level=logging.DEBUG,
                   **arg).to_dict()
    pars = {n: {"value": u["value"], "std_error": u["std_error"], "ci95": u["ci95"],
                "determined": u["determined"]} for n, u in rep["baseline"]["params"].items()}
    how = rep.get("how_far") or {}
    for n, u in (how.get("parameters") or {}).items():
        pars[n] = {"value": u["value"], "std_error": u["std_error"], "ci95": u["ci95"],
                   "determined": u["determined"]}
    effects = {f"{r['effect']}_improvement": r["improvement"] for r in rep["ranking"]}
    for e, vals in (how.get("values") or {}).items():
        effects[e] = vals[0] if len(vals) == 1 else vals
    return {"verdict": rep["verdict"], "free": rep["baseline"]["free"], "parameters": pars,
            "holdout_rmse": how.get("holdout_rmse_after") or rep["baseline"]["holdout_rmse"],
            "holdout_rmse_baseline": rep["baseline"]["holdout_rmse"], "effects": effects,
            "selected": rep["selected"], "fit": {"time_s": rep["timing"]["total_s"]}}


def run_task(task: Task) -> Record:
    """Run one manifest row (on a worker); always returns a result record, ``failed`` with
    the error where anything went wrong."""
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="pam_fleet_") as tmp:
            kind, data, params = _load_inputs(task, tmp)
        decimate = 1
        if kind == "traces" and data and data[0].t_s.size > 1:
            dt = float(data[0].t_s[1] - data[0].t_s[0])
            decimate = max(1, int(round(DECIMATE_TO_S / dt)))
        job = _identify if task["job"] == "identify" else _diagnose
        out = job(kind, data, params, task["free"], decimate)
        return _record(task, "ok", kind=kind, decimate=decimate, **out,
                       time_s=time.perf_counter() - t0)
    except Exception as e:  # noqa: BLE001 -- a failing row must not stop the fleet
        msg = str(e) if isinstance(e, PamError) else f"{type(e).__name__}: {e}"
        return _record(task, "failed", error=msg,
                       traceback=traceback.format_exc(limit=6),
                       time_s=time.perf_counter() - t0)


# -- the run -----------------------------------------------------------------------------------
def _client(scheduler: str | None, workers: int | None) -> tuple[Client, LocalCluster | None]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise PamError("pam fleet needs Dask distributed: pip install 'pam-casadi[fleet]'") \
            from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as e:
            raise PamError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


class Progress:
    """Tasks done / running / failed, and an ETA from the mean time per finished task."""

    total: int
    n_workers: int
    done: int
    failed: int
    t0: float

    def __init__(self, total: int, n_workers: int) -> None:
        self.total, self.n_workers = total, max(1, n_workers)
        self.done = self.failed = 0
        self.t0 = time.perf_counter()

    def line(self) -> str:
        fin = self.done + self.failed
        left = self.total - fin
        el = time.perf_counter() - self.t0
        eta = f"{el / fin * left:.0f} s" if fin else "?"
        running = min(left, self.n_workers)
        return (f"  [{fin}/{self.total}] done {self.done}, running {running}, "
                f"failed {self.failed}, elapsed {el:.0f} s, ETA {eta}")

    def update(self, rec: Record) -> None:
        """Count a finished task; a failure is a warning, the counts a line per task (off a
        terminal: on one, :func:`_gather`'s bar shows them)."""
        if rec["status"] == "ok":
            self.done += 1
        else:
            self.failed += 1
            _log.warning("  FAILED row %s (%s %s): %s", rec["row"], rec["actuator"], rec["date"],
                         rec.get("error", ""))
        if not shows_bar(_log):
            _log.info("%s", self.line())


def _n_workers(client: Client) -> int:
    try:
        return len(client.scheduler_info()["workers"])
    except Exception:  # noqa: BLE001
        return 1


def run_fleet(manifest: Path | str, out: Path | str, job: str = "identify",
              free: Sequence[str] | None = None, scheduler: str | None = None,
              workers: int | None = None, echo: Echo | None = print,
              report: bool = True) -> dict[str, Any]:
    """``pam fleet``: every manifest row as a task; results, then the report.

    Parameters
    ----------
    manifest : str or Path
    out : str or Path
        Result folder (``results/`` inside it; ``fleet.csv``, ``fleet.md``, ``plots/``).
    job : {"identify", "diagnose"}
    free : list of str, optional
        Free set (default :data:`FLEET_FREE` of the data kind; diagnose: the baseline's).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler; default a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: the cores).

    Returns
    -------
    dict
        ``ran``, ``skipped``, ``failed`` (records), ``wall_s``.
    """
    if job not in JOBS:
        raise PamError(f"--job must be one of {', '.join(JOBS)}")
    if free:
        from pam_casadi.params import NAMES
        bad = [n for n in free if n not in NAMES]
        if bad:
            raise PamError(f"--free: unknown parameter name(s) {bad}; see `pam params`")
    rows = load_manifest(manifest)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PamError(f"{out}: exists and is not a folder")
    (out / "results").mkdir(parents=True, exist_ok=True)
    todo, done = plan(rows, out, job, free)
    _log.info("pam fleet: %d rows (%s); %d already done, %d to run", len(rows), job, len(done),
              len(todo))
    t0 = time.perf_counter()
    failed: list[Record] = []
    ran = 0
    if todo:
        client, cluster = _client(scheduler, workers)
        try:
            nw = _n_workers(client)
            sched = client.scheduler
            assert sched is not None  # a connected client
            _log.info("  cluster: %d worker(s) at %s", nw, sched.address)
            prog = Progress(len(todo), nw)
            failed, ran = _gather(client, todo, out, prog)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    summary = {"ran": ran, "skipped": len(done), "failed": failed,
               "wall_s": time.perf_counter() - t0}
    if report:
        from .fleet_report import write_report
        write_report(out, echo=echo)
    return summary


def _gather(client: Client, todo: Sequence[tuple[FleetRow, Task]], out: Path,
            prog: Progress) -> tuple[list[Record], int]:
    from dask.distributed import as_completed
    futures = {}
    for row, task in todo:
        fut = client.submit(run_task, task, key=f"pam-fleet-{row.key}-{task['hash'][:12]}",
                            pure=False, retries=0)
        futures[fut] = (row, task)
    failed, ran = [], 0
    finished: Iterable[Any] = as_completed(futures)
    if shows_bar(_log):
        finished = progress(finished, total=len(futures), desc="pam fleet", logger=_log,
                            unit="task")
    for fut in finished:
        row, task = futures[fut]
        try:
            rec = fut.result()
        except Exception as e:  # noqa: BLE001 -- a worker died or the task was lost
            rec = _record(task, "failed", error=f"{type(e).__name__}: {e}")
        write_text_safely(result_path(out, row), json.dumps(rec, indent=1, default=float)
                          + "\n", force=True)
        ran += 1
        if rec["status"] != "ok":
            failed.append(rec)
        prog.update(rec)
        fut.release()
    return failed, ran
