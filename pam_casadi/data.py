"""Loaders for every table the project reads; errors name the file, row and column.

Rows are counted from 1 for the first data row (the header is row 0). An empty cell means
"not measured" where a loader allows missing values; the text ``nan`` is always an error.
"""
from __future__ import annotations

import csv
import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

from ._typing import FloatArray
from .errors import DataError

#: a table read by its header: column name -> array (floats; text columns as objects)
Columns: TypeAlias = dict[str, NDArray[Any]]

STEADY_COLUMNS = ["t_open_s", "p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa",
                  "p2_final_kpa", "k2_final_percent", "theta_final_deg"]
TRACE_COLUMNS = ["experiment", "t_s", "valve1", "valve2", "theta_deg", "p1_kpa", "p2_kpa",
                 "force1_n", "force2_n"]
TRACE_OPTIONAL = {"force1_n", "force2_n"}
VALVE_COLUMNS = ["t_s", "valve1", "valve2"]
DATASHEET_COLUMNS = ["pressure_kpa", "contraction", "force_n"]
VALVE_CODES = (-1, 0, 1)
FORCE_MAP_COLUMNS = ["rest_length_m", "contraction", "pressure_kpa", "force_n"]
#: optional force-map columns (kept, in the file's order, by ``pam predict``)
FORCE_MAP_OPTIONAL = ["phase", "test", "step", "t_s"]
PHASES = ("inflate", "exhaust")
PULSE_COLUMNS = ["rest_length_m", "contraction", "pulse_ms", "p_before_kpa", "p_after_kpa"]
PULSE_OPTIONAL = ["test", "force_before_n", "force_after_n"]


def read_columns(path: Path | str, required: Sequence[str], optional: Collection[str] = (),
                 text_columns: Collection[str] = ()) -> Columns:
    """Any CSV table by its header: ``{column: array}``, numbers checked (finite; an empty
    cell is NaN, "not measured"), ``text_columns`` kept as text.

    Raises
    ------
    DataError
        Naming the file, and the row and column where known: missing, unknown or repeated
        columns, no rows, a row with the wrong number of fields, a cell that is no number.
    """
    return _read_rows(path, required, optional, text_columns)


def _read_rows(path: Path | str, required: Sequence[str], optional: Collection[str] = (),
               text_columns: Collection[str] = ()) -> Columns:
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read file: {e}") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise DataError(path, "file is empty; expected a header " + ",".join(required))
    header = [c.strip() for c in rows[0]]
    unknown = [c for c in header if c not in required and c not in optional]
    missing = [c for c in required if c not in header]
    dup = sorted({c for c in header if header.count(c) > 1})
    if missing or unknown or dup:
        parts = []
        if missing:
            parts.append(f"missing column(s) {missing}")
        if unknown:
            parts.append(f"unknown column(s) {unknown}")
        if dup:
            parts.append(f"repeated column(s) {dup}")
        raise DataError(path, "; ".join(parts) + "; expected header "
                        + ",".join(list(required) + [o for o in optional if o in header]),
                        row=0)
    if len(rows) < 2:
        raise DataError(path, "no data rows after the header")
    cols: dict[str, list[Any]] = {c: [] for c in header}
    for i, r in enumerate(rows[1:], start=1):
        if len(r) != len(header):
            raise DataError(path, f"has {len(r)} fields, the header has {len(header)}", row=i)
        for c, v in zip(header, r):
            v = v.strip()
            if c in text_columns:
                cols[c].append(v)
                continue
            if v == "":
                cols[c].append(math.nan)  # missing, checked by the caller
                continue
            try:
                x = float(v)
            except ValueError:
                raise DataError(path, f"'{v}' is not a number", row=i, column=c) from None
            if not math.isfinite(x):
                raise DataError(path, f"'{v}' is not a finite number (leave the cell empty "
                                "if it was not measured)", row=i, column=c)
            cols[c].append(x)
    return {c: (np.array(v, dtype=object) if c in text_columns else np.array(v, float))
            for c, v in cols.items()}


def _require_present(path: Path | str, cols: Mapping[str, NDArray[Any]],
                     names: Iterable[str]) -> None:
    for c in names:
        bad = np.flatnonzero(np.isnan(cols[c]))
        if bad.size:
            raise DataError(path, "value missing (this column must be filled)",
                            row=int(bad[0]) + 1, column=c)


def _check_codes(path: Path | str, cols: Mapping[str, NDArray[Any]], names: Iterable[str],
                 offset: int = 0) -> None:
    for c in names:
        for i, v in enumerate(cols[c]):
            if v not in VALVE_CODES:
                raise DataError(path, f"valve code {v:g} is not -1 (exhaust), 0 (hold) or "
                                "+1 (fill)", row=i + 1 + offset, column=c)


def load_datasheet(path: Path | str) -> Columns:
    """FESTO force points: ``pressure_kpa`` (gauge), ``contraction`` (fraction), ``force_n``."""
    cols = _read_rows(path, DATASHEET_COLUMNS)
    _require_present(path, cols, DATASHEET_COLUMNS)
    return cols


def load_steady_table(path: Path | str, allow_missing: bool = False) -> Columns:
    """Steady-state table with the columns of :data:`STEADY_COLUMNS`.

    Parameters
    ----------
    path : str or Path
    allow_missing : bool
        If True, empty cells in the final-value columns are kept as NaN (not measured).
        ``t_open_s`` and the initial pressures must always be present.

    Returns
    -------
    dict
        Column name -> float array (pressures gauge kPa, k2 in %, theta in degrees).
    """
    if allow_missing:
        # final-value columns may be absent altogether: then they are "not measured"
        cols = _read_rows(path, STEADY_COLUMNS[:3], optional=STEADY_COLUMNS[3:])
        n = len(cols["t_open_s"])
        for c in STEADY_COLUMNS[3:]:
            cols.setdefault(c, np.full(n, np.nan))
        if all(np.all(np.isnan(cols[c])) for c in STEADY_COLUMNS[3:]):
            raise DataError(path, "no measured final values: the table needs at least one of "
                            + ", ".join(STEADY_COLUMNS[3:]), row=0)
    else:
        cols = _read_rows(path, STEADY_COLUMNS)
    _require_present(path, cols, STEADY_COLUMNS[:3] if allow_missing else STEADY_COLUMNS)
    for i, t in enumerate(cols["t_open_s"]):
        if t < 0:
            raise DataError(path, f"opening time {t:g} s is negative", row=i + 1,
                            column="t_open_s")
    for c in ("p1_initial_kpa", "p2_initial_kpa", "p1_final_kpa", "p2_final_kpa"):
        for i, v in enumerate(cols[c]):
            if v < -101.325:
                raise DataError(path, f"gauge pressure {v:g} kPa is below vacuum", row=i + 1,
                                column=c)
    for i, (pi, pf) in enumerate(zip(cols["p2_initial_kpa"], cols["p2_final_kpa"])):
        if cols["t_open_s"][i] > 0 and np.isfinite(pf) and pf > pi + 1e-9:
            raise DataError(path, f"final pressure {pf:g} kPa exceeds the initial {pi:g} kPa "
                            "after an exhaust of muscle 2", row=i + 1, column="p2_final_kpa")
    return cols


def load_valve_file(path: Path | str) -> Columns:
    """Valve sequence: ``t_s,valve1,valve2``; each row's codes hold until the next row.

    Returns
    -------
    dict
        ``t_s`` (strictly increasing, first >= 0), ``valve1``, ``valve2`` (ints in -1, 0, 1).
    """
    cols = _read_rows(path, VALVE_COLUMNS)
    _require_present(path, cols, VALVE_COLUMNS)
    _check_codes(path, cols, ["valve1", "valve2"])
    t = cols["t_s"]
    if t[0] < 0:
        raise DataError(path, f"time {t[0]:g} s is negative", row=1, column="t_s")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 2
        raise DataError(path, f"time {t[i - 1]:g} s does not increase (previous row "
                        f"{t[i - 2]:g} s)", row=i, column="t_s")
    return {"t_s": t, "valve1": cols["valve1"].astype(int), "valve2": cols["valve2"].astype(int)}


def load_traces(path: Path | str, allow_missing: bool = True) -> dict[str, Columns]:
    """Trace CSV (columns of :data:`TRACE_COLUMNS`, the force columns optional).

    Returns
    -------
    dict
        Experiment name -> dict of column arrays, in file order. Within each experiment
        ``t_s`` strictly increases and valve codes are -1, 0 or +1. Empty measurement cells
        are NaN (not measured) when ``allow_missing``.
    """
    signals = ["theta_deg", "p1_kpa", "p2_kpa"]
    if allow_missing:
        # any measured signal may be absent: it is then not measured (NaN)
        cols = _read_rows(path, ["experiment", "t_s", "valve1", "valve2"],
                          optional=signals + sorted(TRACE_OPTIONAL), text_columns=("experiment",))
        n = len(cols["t_s"])
        for c in signals:
            cols.setdefault(c, np.full(n, np.nan))
        if all(np.all(np.isnan(cols[c])) for c in signals + sorted(TRACE_OPTIONAL) if c in cols):
            raise DataError(path, "no measured signal: the file needs at least one of "
                            + ", ".join(signals + sorted(TRACE_OPTIONAL)), row=0)
    else:
        cols = _read_rows(path, [c for c in TRACE_COLUMNS if c not in TRACE_OPTIONAL],
                          optional=TRACE_OPTIONAL, text_columns=("experiment",))
    _require_present(path, cols, ["t_s", "valve1", "valve2"])
    if not allow_missing:
        _require_present(path, cols, signals)
    _check_codes(path, cols, ["valve1", "valve2"])
    names = list(dict.fromkeys(cols["experiment"]))
    out: dict[str, Columns] = {}
    for name in names:
        idx = np.flatnonzero(cols["experiment"] == name)
        if name == "":
            raise DataError(path, "experiment name is empty", row=int(idx[0]) + 1,
                            column="experiment")
        t = cols["t_s"][idx]
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(idx[bad[0] + 1]) + 1
            raise DataError(path, f"time {t[bad[0] + 1]:g} s does not increase within "
                            f"experiment '{name}'", row=i, column="t_s")
        out[name] = {c: v[idx] for c, v in cols.items() if c != "experiment"}
    return out


def write_csv(path: Path | str, columns: Sequence[str],
              data: Mapping[str, Sequence[Any] | NDArray[Any]], force: bool = False,
              fmt: str = "{:.10g}") -> Path:
    """Write columns (name -> sequence) as CSV, refusing to overwrite unless ``force``."""
    from .io import write_text_safely
    n = len(data[columns[0]])
    lines = [",".join(columns)]
    for i in range(n):
        cells = []
        for c in columns:
            v = data[c][i]
            if isinstance(v, str):
                cells.append(v)
            elif isinstance(v, (int, np.integer)):
                cells.append(str(int(v)))
            elif v is None or (isinstance(v, float) and math.isnan(v)):
                cells.append("")
            else:
                cells.append(fmt.format(float(v)))
        lines.append(",".join(cells))
    return write_text_safely(path, "\n".join(lines) + "\n", force=force)


def _check_isometric(path: Path | str, cols: Mapping[str, NDArray[Any]]) -> None:
    for i, (l0, k) in enumerate(zip(cols["rest_length_m"], cols["contraction"]), start=1):
        if not 0 < l0 <= 5:
            raise DataError(path, f"rest length {l0:g} m is not in (0, 5] m", row=i,
                            column="rest_length_m")
        if not -0.1 <= k < 0.4:
            raise DataError(path, f"contraction {k:g} is not a fraction in [-0.1, 0.4) "
                            "(0.10 means 10 %)", row=i, column="contraction")


def load_force_map(path: Path | str) -> dict[str, Any]:
    """Isometric force measurements: ``rest_length_m``, ``contraction`` (fraction),
    ``pressure_kpa`` (gauge), ``force_n``; optional ``phase`` (inflate / exhaust, empty =
    unknown), ``test``, ``step``, ``t_s``.

    Returns
    -------
    dict
        Column -> array (``phase`` as strings), and ``"_header"``: the file's columns in
        its order.
    """
    cols: dict[str, Any] = _read_rows(path, FORCE_MAP_COLUMNS, optional=FORCE_MAP_OPTIONAL,
                                      text_columns=("phase",))
    _require_present(path, cols, FORCE_MAP_COLUMNS)
    _check_isometric(path, cols)
    for i, v in enumerate(cols["pressure_kpa"], start=1):
        if v < -101.325:
            raise DataError(path, f"gauge pressure {v:g} kPa is below vacuum", row=i,
                            column="pressure_kpa")
    if "phase" in cols:
        for i, v in enumerate(cols["phase"], start=1):
            if v not in PHASES + ("",):
                raise DataError(path, f"phase '{v}' is not 'inflate' or 'exhaust'", row=i,
                                column="phase")
    with open(path, newline="") as f:
        cols["_header"] = [c.strip() for c in next(csv.reader(f))]
    return cols


def load_pulses(path: Path | str) -> dict[str, Any]:
    """Pressure rise per inlet pulse of an isometric muscle: ``rest_length_m``,
    ``contraction``, ``pulse_ms`` (inlet opening command [ms]), ``p_before_kpa``,
    ``p_after_kpa`` (gauge plateaus before and after the pulse); optional ``test``,
    ``force_before_n``, ``force_after_n`` (may be empty). ``p_after_kpa`` may be empty
    (to be predicted).

    Returns
    -------
    dict
        Column -> array, and ``"_header"``: the file's columns in its order.
    """
    cols: dict[str, Any] = _read_rows(path, PULSE_COLUMNS, optional=PULSE_OPTIONAL)
    _require_present(path, cols, PULSE_COLUMNS[:4])
    _check_isometric(path, cols)
    for i, v in enumerate(cols["pulse_ms"], start=1):
        if not 0 < v <= 1000:
            raise DataError(path, f"pulse of {v:g} ms is not in (0, 1000] ms", row=i,
                            column="pulse_ms")
    for c in ("p_before_kpa", "p_after_kpa"):
        for i, v in enumerate(cols[c], start=1):
            if v < -101.325:
                raise DataError(path, f"gauge pressure {v:g} kPa is below vacuum", row=i,
                                column=c)
    with open(path, newline="") as f:
        cols["_header"] = [c.strip() for c in next(csv.reader(f))]
    return cols


SERIES_COLUMNS = ["rest_length_m", "contraction", "t_s", "pulse_ms", "pressure_kpa"]
SERIES_OPTIONAL = ["test"]
#: the rig's raw format: its valve commands sampled on the readings' grid (1 while the
#: valve is commanded open), ``inlet_cmd`` in place of ``pulse_ms``, these optional (its
#: force reading is not used)
SERIES_RAW_OPTIONAL = ["outlet_cmd", "force_n"]


def _openings_ms(path: Path | str, cols: Mapping[str, NDArray[Any]], column: str,
                 rows: NDArray[Any]) -> FloatArray:
    """Per row of one series, the opening [ms] of the command that rises there (0 where
    none rises), from a 0/1 command ``column`` sampled on the readings' grid.

    An opening lasts from the row where its command rises to the first row where it is 0
    again: to within one sample spacing ``dt`` (the spacing at the rising rows). One
    commanded width sampled at different phases of the grid spans runs one sample apart:
    when all of a series' openings of this command lie within ``dt`` of the shortest,
    each is read as the shortest (the width of that sampled command); otherwise each as
    its own. A command still open at the series' end lasts to its last row plus ``dt``.
    """
    cmd = cols[column][rows]
    for i, v in zip(rows, cmd):
        if v not in (0.0, 1.0):
            raise DataError(path, f"command {v:g} is neither 0 (closed) nor 1 (open)",
                            row=int(i) + 1, column=column)
    out = np.zeros(rows.size)
    t = cols["t_s"][rows]
    rises = np.flatnonzero((cmd > 0) & (np.r_[0.0, cmd[:-1]] == 0))
    if rows.size < 2 or not rises.size:
        return out
    dt = float(np.median(np.diff(t)[np.minimum(rises, rows.size - 2)]))
    widths = np.empty(rises.size)
    for k, j in enumerate(rises):
        closed = np.flatnonzero(cmd[j:] == 0)
        widths[k] = (t[j + closed[0]] if closed.size else t[-1] + dt) - t[j]
    if widths.max() - widths.min() <= dt * (1 + 1e-6):
        widths[:] = widths.min()
    out[rises] = 1e3 * widths
    return out


def load_pressure_series(path: Path | str) -> dict[str, Any]:
    """Raw pressure series of isometric muscles filled by inlet pulses: ``rest_length_m``,
    ``contraction`` (fraction), ``t_s`` [s], ``pulse_ms`` (the inlet opening commanded at
    that row's time [ms], 0 where none starts), ``pressure_kpa`` (gauge reading, may be
    empty); optional ``test``. A series is the rows of one (rest length, contraction,
    test), its times strictly increasing.

    The rig's raw format is read too: ``inlet_cmd`` (and optionally ``outlet_cmd``) in
    place of ``pulse_ms``, each 1 while its valve is commanded open, on the readings' own
    grid (``force_n`` may be present and is not used). Each opening starts where its
    command rises; its width is read from its run of open samples (:func:`_openings_ms`):
    ``pulse_ms`` of the inlet's, ``exhaust_ms`` of the outlet's (to atmosphere).

    Returns
    -------
    dict
        Column -> array (``exhaust_ms`` too, zero without outlet commands), and
        ``"_series"``: list of ``(rest_length_m, contraction, test, row indices)`` in file
        order.
    """
    raw = _header_has(path, "inlet_cmd")
    cols: dict[str, Any] = (
        _read_rows(path, [c for c in SERIES_COLUMNS if c != "pulse_ms"] + ["inlet_cmd"],
                   optional=SERIES_OPTIONAL + SERIES_RAW_OPTIONAL) if raw
        else _read_rows(path, SERIES_COLUMNS, optional=SERIES_OPTIONAL))
    _require_present(path, cols, SERIES_COLUMNS[:3] + (["inlet_cmd"] if raw else ["pulse_ms"])
                     + (["outlet_cmd"] if "outlet_cmd" in cols else []))
    _check_isometric(path, cols)
    test = cols["test"] if "test" in cols else np.zeros(len(cols["t_s"]))
    if not raw:
        for i, v in enumerate(cols["pulse_ms"], start=1):
            if not 0 <= v <= 1000:
                raise DataError(path, f"pulse of {v:g} ms is not in [0, 1000] ms", row=i,
                                column="pulse_ms")
    for i, v in enumerate(cols["pressure_kpa"], start=1):
        if v < -101.325:
            raise DataError(path, f"gauge pressure {v:g} kPa is below vacuum", row=i,
                            column="pressure_kpa")
    series: dict[tuple[Any, Any, Any], list[int]] = {}
    order: list[tuple[Any, Any, Any]] = []
    for i, key in enumerate(zip(cols["rest_length_m"], cols["contraction"], test)):
        if key not in series:
            series[key] = []
            order.append(key)
        rows = series[key]
        if rows and cols["t_s"][i] <= cols["t_s"][rows[-1]]:
            raise DataError(path, f"time {cols['t_s'][i]:g} s does not increase within its "
                            "series (rest length, contraction, test)", row=i + 1, column="t_s")
        rows.append(i)
    cols["_series"] = [(float(k[0]), float(k[1]), k[2], np.array(series[k])) for k in order]
    n = len(cols["t_s"])
    if raw:
        cols["pulse_ms"], cols["exhaust_ms"] = np.zeros(n), np.zeros(n)
        for *_, rows in cols["_series"]:
            cols["pulse_ms"][rows] = _openings_ms(path, cols, "inlet_cmd", rows)
            if "outlet_cmd" in cols:
                cols["exhaust_ms"][rows] = _openings_ms(path, cols, "outlet_cmd", rows)
    else:
        cols["exhaust_ms"] = np.zeros(n)
    return cols


def _header_has(path: Path | str, column: str) -> bool:
    """Whether the first non-empty line of ``path`` names ``column`` (False when the file
    cannot be read: the reader then says why)."""
    try:
        with open(path, newline="") as f:
            for row in csv.reader(f):
                if any(c.strip() for c in row):
                    return column in {c.strip() for c in row}
    except (OSError, UnicodeDecodeError):
        return False
    return False
