"""FMU export: the actuator as an FMI 2.0 Functional Mock-up Unit (Model Exchange and
Co-Simulation in one archive), for Simulink, OpenModelica, Dymola, FMPy.

Route. CasADi 3.8's ``DaeBuilder.export_fmu`` was evaluated and not used: it is marked
experimental, writes FMI 3.0 Model Exchange only (no FMI 2.0, no Co-Simulation), a trial
with CasADi 3.8.2 gave Float64 variables only (no Integer valve inputs to range-check),
and it needs the model re-entered as DaeBuilder variables and equations instead of the
functions every other part uses. The FMU is therefore a thin hand-written FMI 2.0
wrapper in C (``pam_casadi/fmi/pam_fmu.c``, about 480 lines, no physics) around CasADi's
generated C of those very functions: ``build_model().ode`` (Model Exchange derivatives),
``build_model().outputs`` (sensor readings and forces) and
:func:`pam_casadi.simulate.rk4_step_function` (the Co-Simulation step). The wrapper gives
Integer valve inputs rejected out of range, tunable parameters with units, and a
fixed-step RK4 Co-Simulation.

Interface (value references in :func:`fmu_variables`):

========================  ==========  =======  ==========  ================================
name                      causality   type     unit        meaning
========================  ==========  =======  ==========  ================================
valve1, valve2            input       Integer  -           -1 exhaust, 0 hold, +1 fill
theta_deg                 output      Real     deg         arm angle
p1_kpa, p2_kpa            output      Real     kPa         sensor readings (gauge)
force1_n, force2_n        output      Real     N           muscle tensions, eqs. (1)-(5)
theta_rad, omega_rad_s    local       Real     rad, rad/s  states (continuous)
p1_pa, p2_pa              local       Real     Pa          states, absolute pressures
der(...)                  local       Real     ...         their derivatives, eq. (14), (8)
k1, k2                    local       Real     -           contractions
(every params.NAMES)      parameter   Real     SPECS unit  tunable, start from the set
theta0_deg, p1_0_kpa,     parameter   Real     deg, kPa    fixed: initial state (true gauge
p2_0_kpa                                                   pressures)
cs_step_s                 parameter   Real     s           fixed: Co-Simulation RK4 step
========================  ==========  =======  ==========  ================================

Co-Simulation: ``fmi2DoStep`` splits the communication step into whole RK4 steps of
``cs_step_s`` (default 0.1 ms, the paper's), the last one shortened to end on the
communication point. The valve codes act at once: ``valve_delay_s`` must stay 0 in the
FMU (the importing tool models a delay); the 4-state model ignores ``hysteresis_n``.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from . import __version__
from .actuator import OUTPUT_NAMES, STATE_NAMES, build_model
from .errors import PamError
from .export import generate_c
from .io import check_writable
from .params import NAMES, P0_KPA, SPEC_BY_NAME, ParameterSet
from .paths import template_file
from .schedule import ValveSchedule
from .simulate import rk4_step_function

_log = logging.getLogger(__name__)

MODEL_IDENTIFIER = "pam_actuator"
FMI_HEADERS = ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"]
#: the Modelica Association's FMI 2.0 headers and their licence, as published (third party),
#: package data in ``fmi/vendor/``
FMI_VENDOR = "vendor"
WRAPPER = "pam_fmu.c"
GENERATED = "pam_fmu_model"
KINDS = ("me", "cs", "both")
DESCRIPTION = ("One-DOF antagonistic pneumatic-muscle actuator: two FESTO MAS-20 muscles on "
               "a chain gear, each with an on/off 3/3 valve (pam-casadi model)")
X_UNITS = ["rad", "rad/s", "Pa", "Pa"]
DX_UNITS = ["rad/s", "rad/s2", "Pa/s", "Pa/s"]
X_NOMINAL = [1.0, 1.0, 1e5, 1e5]
Y_UNITS: list[str | None] = ["deg", "kPa", "kPa", "N", "N", None, None]
Y_DESCRIPTIONS = [
    "arm angle", "muscle 1 pressure as its sensor reads it (gauge, plus sensor offset)",
    "muscle 2 pressure as its sensor reads it (gauge, plus sensor offset)",
    "muscle 1 tension, spring plus damper (eqs. 1-5)",
    "muscle 2 tension, spring plus damper (eqs. 1-5)",
    "muscle 1 contraction (fraction)", "muscle 2 contraction (fraction)"]
X_DESCRIPTIONS = ["arm angle", "arm angular speed", "muscle 1 absolute pressure",
                  "muscle 2 absolute pressure"]
N_OUTPUTS = 5  # y rows 0-4 are outputs, k1 and k2 locals


@dataclass
class FmuVariable:
    """One ScalarVariable of ``modelDescription.xml``.

    Attributes
    ----------
    name, type, causality, variability : str
        FMI 2.0 attributes (``type`` "Real" or "Integer").
    vr : int
        Value reference (per type).
    unit, description : str or None
    start : float or None
    initial : str or None
    derivative : int or None
        1-based index of the state this variable is the derivative of.
    extra : dict
        Further attributes of the type element (min, max, nominal).
    """

    name: str
    type: str
    vr: int
    causality: str
    variability: str
    unit: str | None = None
    description: str | None = None
    start: float | None = None
    initial: str | None = None
    derivative: int | None = None
    extra: dict[str, float] | None = None


def fmi_unit(unit: str | None) -> str | None:
    """The Modelica/FMI spelling of a :data:`~pam_casadi.params.SPECS` unit, or None for
    dimensionless: ``"kg m2"`` -> ``"kg.m2"``, ``"N/kPa^2"`` -> ``"N/kPa2"``, ``"-"`` -> None."""
    if unit in (None, "-"):
        return None
    unit = unit.replace(" ", ".")
    if "^" in unit:
        base, power = unit.split("^")
        unit = {"0": base.split("/")[0], "1": base}.get(power, base + power)
    return unit


#: SI base exponents (kg, m, s, K, rad) and factor of each unit the FMU uses.
_BASE_UNITS = {
    "rad": (0, 0, 0, 0, 1, 1.0), "deg": (0, 0, 0, 0, 1, np.pi / 180),
    "rad/s": (0, 0, -1, 0, 1, 1.0),
    "rad/s2": (0, 0, -2, 0, 1, 1.0), "Pa": (1, -1, -2, 0, 0, 1.0), "kPa": (1, -1, -2, 0, 0, 1e3),
    "Pa/s": (1, -1, -3, 0, 0, 1.0), "N": (1, 1, -2, 0, 0, 1.0), "m": (0, 1, 0, 0, 0, 1.0),
    "kg.m2": (1, 2, 0, 0, 0, 1.0), "m2.s": (0, 2, 1, 0, 0, 1.0), "m3": (0, 3, 0, 0, 0, 1.0),
    "m3/(s.Pa)": (-1, 4, 1, 0, 0, 1.0), "1/MPa": (-1, 1, 2, 0, 0, 1e-6),
    "K": (0, 0, 0, 1, 0, 1.0), "N.m": (1, 2, -2, 0, 0, 1.0), "s": (0, 0, 1, 0, 0, 1.0),
}


def _base_unit(unit: str) -> dict[str, str] | None:
    """Base-unit attributes of ``unit`` (``N/kPa<j>`` computed), or None if unknown."""
    if unit in _BASE_UNITS:
        kg, m, s, k, rad, factor = _BASE_UNITS[unit]
    elif unit.startswith("N/kPa"):
        j = int(unit[5:] or 1)  # N / kPa^j = kg^(1-j) m^(1+j) s^(2j-2) / 1000^j
        kg, m, s, k, rad, factor = 1 - j, 1 + j, 2 * j - 2, 0, 0, 1e-3 ** j
    else:
        return None
    attrs = {key: str(v) for key, v in zip(("kg", "m", "s", "K", "rad"), (kg, m, s, k, rad))
             if v}
    if factor != 1.0:
        attrs["factor"] = repr(float(factor))
    return attrs


def fmu_variables(params: ParameterSet, cs_step_s: float = 1e-4) -> list[FmuVariable]:
    """The FMU's variables, in ``modelDescription.xml`` order, with value references.

    Reals: states 0-3, derivatives 4-7, outputs and locals ``y`` 8-14, the model
    parameters from 15 in :data:`~pam_casadi.params.NAMES` order, then ``theta0_deg``,
    ``p1_0_kpa``, ``p2_0_kpa`` and ``cs_step_s``. Integers: ``valve1`` 0, ``valve2`` 1.

    Returns
    -------
    list of FmuVariable
    """
    v: list[FmuVariable] = []
    for i, name in enumerate(STATE_NAMES):
        v.append(FmuVariable(name, "Real", i, "local", "continuous", X_UNITS[i],
                             X_DESCRIPTIONS[i], initial="calculated",
                             extra={"nominal": X_NOMINAL[i]}))
    for i, name in enumerate(STATE_NAMES):
        v.append(FmuVariable(f"der({name})", "Real", 4 + i, "local", "continuous",
                             DX_UNITS[i], f"time derivative of {name}", derivative=i + 1))
    for i, name in enumerate(OUTPUT_NAMES):
        v.append(FmuVariable(name, "Real", 8 + i, "output" if i < N_OUTPUTS else "local",
                             "continuous", Y_UNITS[i], Y_DESCRIPTIONS[i], initial="calculated"))
    vr = 8 + len(OUTPUT_NAMES)
    for i, name in enumerate(NAMES):
        spec = SPEC_BY_NAME[name]
        v.append(FmuVariable(name, "Real", vr + i, "parameter", "tunable", fmi_unit(spec.unit),
                             f"{spec.description} (source: {spec.source})", float(params[name]),
                             "exact"))
    vr += len(NAMES)
    fixed = [("theta0_deg", "deg", "initial arm angle", 0.0),
             ("p1_0_kpa", "kPa", "initial gauge pressure of muscle 1 (true, not the reading)",
              P0_KPA),
             ("p2_0_kpa", "kPa", "initial gauge pressure of muscle 2 (true, not the reading)",
              P0_KPA),
             ("cs_step_s", "s", "Co-Simulation RK4 step; each communication step is split "
              "into whole steps, the last one shortened", float(cs_step_s))]
    for k, (name, unit, text, start) in enumerate(fixed):
        v.append(FmuVariable(name, "Real", vr + k, "parameter", "fixed", unit, text, start,
                             "exact"))
    for k in range(2):
        v.append(FmuVariable(f"valve{k + 1}", "Integer", k, "input", "discrete", None,
                             f"command of valve {k + 1}: -1 exhaust, 0 hold, +1 fill", 0.0,
                             extra={"min": -1, "max": 1}))
    return v


def _model_structure(root: ET.Element, variables: Sequence[FmuVariable]) -> None:
    """``<ModelStructure>`` from the CasADi sparsity of ``ode`` and ``outputs``."""
    model = build_model()
    index = {var.name: i + 1 for i, var in enumerate(variables)}
    x_idx = [index[n] for n in STATE_NAMES]
    u_idx = [index["valve1"], index["valve2"]]
    jx, ju = model.ode.jac_sparsity(0, 0), model.ode.jac_sparsity(0, 1)
    jy = model.outputs.jac_sparsity(0, 0)

    def deps(sp: ca.Sparsity, row: int, idx: list[int]) -> list[int]:
        return [idx[j] for j in np.flatnonzero(_dense_pattern(sp)[row])]

    def unknown(parent: ET.Element, var_index: int, dep: Sequence[int] | None) -> None:
        attrs = {"index": str(var_index)}
        if dep is not None:
            attrs["dependencies"] = " ".join(str(d) for d in sorted(dep))
        ET.SubElement(parent, "Unknown", attrs)

    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for i, name in enumerate(OUTPUT_NAMES[:N_OUTPUTS]):
        unknown(outs, index[name], deps(jy, i, x_idx))
    ders = ET.SubElement(ms, "Derivatives")
    for i, name in enumerate(STATE_NAMES):
        unknown(ders, index[f"der({name})"], deps(jx, i, x_idx) + deps(ju, i, u_idx))
    init = ET.SubElement(ms, "InitialUnknowns")
    initial = sorted([index[n] for n in OUTPUT_NAMES[:N_OUTPUTS]] + x_idx
                     + [index[f"der({n})"] for n in STATE_NAMES])
    for i in initial:
        unknown(init, i, None)  # no dependencies listed: depends on all knowns


def _dense_pattern(sparsity: ca.Sparsity) -> NDArray[np.bool_]:
    """Boolean dense matrix of a CasADi sparsity pattern."""
    out = np.zeros((sparsity.size1(), sparsity.size2()), dtype=bool)
    rows, cols = sparsity.get_triplet()
    out[rows, cols] = True
    return out


def _fmt(value: float) -> str:
    """A float as FMI writes it (shortest round-trip repr)."""
    return repr(float(value))


def _unit_definitions(root: ET.Element, variables: Sequence[FmuVariable]) -> None:
    """``<UnitDefinitions>``: every unit a variable uses, with its SI base units."""
    units = sorted({var.unit for var in variables if var.unit})
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in units:
        el = ET.SubElement(defs, "Unit", {"name": unit})
        base = _base_unit(unit)
        if base:
            ET.SubElement(el, "BaseUnit", base)


def _scalar_variables(root: ET.Element, variables: Sequence[FmuVariable]) -> None:
    """``<ModelVariables>``, one ``<ScalarVariable>`` per :class:`FmuVariable`."""
    mv = ET.SubElement(root, "ModelVariables")
    for var in variables:
        attrs = {"name": var.name, "valueReference": str(var.vr), "causality": var.causality,
                 "variability": var.variability}
        if var.initial:
            attrs["initial"] = var.initial
        if var.description:
            attrs["description"] = var.description
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        typed: dict[str, str] = {}
        if var.unit:
            typed["unit"] = var.unit
        if var.derivative is not None:
            typed["derivative"] = str(var.derivative)
        for key, value in (var.extra or {}).items():
            typed[key] = str(value) if var.type == "Integer" else _fmt(value)
        if var.start is not None:
            typed["start"] = str(int(var.start)) if var.type == "Integer" else _fmt(var.start)
        ET.SubElement(sv, var.type, typed)


def _kind_elements(root: ET.Element, kind: str, sources: Sequence[str]) -> None:
    """``<ModelExchange>`` and/or ``<CoSimulation>`` with their capabilities and sources."""
    common = {"modelIdentifier": MODEL_IDENTIFIER, "canNotUseMemoryManagementFunctions": "true",
              "canGetAndSetFMUstate": "false", "canSerializeFMUstate": "false",
              "providesDirectionalDerivative": "false"}
    specific = {"me": ("ModelExchange", {"completedIntegratorStepNotNeeded": "true"}),
                "cs": ("CoSimulation", {"canHandleVariableCommunicationStepSize": "true",
                                        "canInterpolateInputs": "false",
                                        "maxOutputDerivativeOrder": "0"})}
    for key in ("me", "cs"):
        if kind in (key, "both"):
            tag, attrs = specific[key]
            el = ET.SubElement(root, tag, {**common, **attrs})
            files = ET.SubElement(el, "SourceFiles")
            for name in sources:
                ET.SubElement(files, "File", {"name": name})


def model_description(variables: Sequence[FmuVariable], kind: str, guid: str,
                      sources: Sequence[str]) -> str:
    """The text of ``modelDescription.xml`` (FMI 2.0).

    Parameters
    ----------
    variables : list of FmuVariable
        From :func:`fmu_variables`.
    kind : {"me", "cs", "both"}
    guid : str
        Also compiled into the binary, which refuses another.
    sources : list of str
        The C files to compile (``sources/`` of the FMU).
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": MODEL_IDENTIFIER, "guid": guid,
        "description": DESCRIPTION, "generationTool": f"pam-casadi {__version__} (CasADi C)",
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    _kind_elements(root, kind, sources)
    _unit_definitions(root, variables)
    ET.SubElement(root, "LogCategories").extend(
        [ET.Element("Category", {"name": "logStatusError",
                                 "description": "rejected inputs, parameters and failures"})])
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": "3.0",
                                              "tolerance": "1e-06", "stepSize": "0.001"})
    _scalar_variables(root, variables)
    _model_structure(root, variables)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def fmu_functions() -> list[ca.Function]:
    """The CasADi functions compiled into the FMU: the model's own ``pam_ode``,
    ``pam_outputs`` and one RK4 step ``pam_step`` (the same as
    :func:`pam_casadi.simulate.rk4_step_function`)."""
    model = build_model()
    return [model.ode, model.outputs, rk4_step_function(1)]


def _c_array(values: Iterable[Any], fmt: Callable[[Any], str] = _fmt) -> str:
    """A C array initialiser ``{a, b, ...}`` of ``values``, each written by ``fmt``."""
    return "{" + ", ".join(fmt(v) for v in values) + "}"


def config_header(variables: Sequence[FmuVariable], functions: Sequence[ca.Function], kind: str,
                  guid: str) -> str:
    """``pam_fmu_config.h``: GUID, value-reference layout, start values, names and the
    CasADi work sizes that ``pam_fmu.c`` is compiled with."""
    reals = [v for v in variables if v.type == "Real"]
    by_name = {v.name: v.vr for v in reals}
    vr_p, n_r = by_name[NAMES[0]], len(reals)
    sizes = {k: max(getattr(f, "sz_" + k)() for f in functions) for k in ("arg", "res", "iw", "w")}
    lines = [
        "/* Generated by pam_casadi.fmu.export_fmu: layout of the FMU's variables. */",
        f'#define PAM_GUID "{guid}"',
        f"#define PAM_HAS_ME {int(kind in ('me', 'both'))}",
        f"#define PAM_HAS_CS {int(kind in ('cs', 'both'))}",
        "#define PAM_NX 4", f"#define PAM_NP {len(NAMES)}", f"#define PAM_NR {n_r}",
        f"#define PAM_VR_X {by_name[STATE_NAMES[0]]}",
        f"#define PAM_VR_DX {by_name['der(' + STATE_NAMES[0] + ')']}",
        f"#define PAM_VR_Y {by_name[OUTPUT_NAMES[0]]}", f"#define PAM_VR_P {vr_p}",
        f"#define PAM_VR_INIT {by_name['theta0_deg']}",
        f"#define PAM_VR_CS_STEP {by_name['cs_step_s']}",
        f"#define PAM_I_P_ATM {NAMES.index('p_atm_pa')}",
        f"#define PAM_I_VALVE_DELAY {NAMES.index('valve_delay_s')}",
        f"#define PAM_X_NOMINAL {_c_array(X_NOMINAL)}",
        "#define PAM_REAL_START " + _c_array(
            [v.start or 0.0 for v in sorted(reals, key=lambda v: v.vr)]),
        "#define PAM_REAL_NAMES " + _c_array(
            [v.name for v in sorted(reals, key=lambda v: v.vr)], lambda n: f'"{n}"'),
    ] + [f"#define PAM_SZ_{k.upper()} {max(int(n), 1)}" for k, n in sizes.items()]
    return "\n".join(lines) + "\n"


def documentation_html(variables: Sequence[FmuVariable], params: ParameterSet,
                       cs_step_s: float) -> str:
    """``documentation/index.html``: what the model is, its interface and its limits."""
    from html import escape

    def rows(selected: Iterable[FmuVariable]) -> str:
        return "\n".join(
            f"<tr><td><code>{escape(v.name)}</code></td><td>{v.causality}</td><td>{v.type}</td>"
            f"<td>{escape(v.unit or '-')}</td><td>{'' if v.start is None else v.start}</td>"
            f"<td>{escape(v.description or '')}</td></tr>" for v in selected)

    head = ("<tr><th>name</th><th>causality</th><th>type</th><th>unit</th><th>start</th>"
            "<th>description</th></tr>")
    signals = [v for v in variables if v.causality in ("input", "output", "local")]
    parameters = [v for v in variables if v.causality == "parameter"]
    preset = escape(str(params.meta.get("preset", "custom")))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{MODEL_IDENTIFIER}</title></head><body>
<h1>{MODEL_IDENTIFIER}: pneumatic-muscle actuator (pam-casadi)</h1>
<p>{escape(DESCRIPTION)}. States: arm angle theta [rad], speed omega [rad/s], absolute
muscle pressures p1, p2 [Pa]. Dynamics: J d(omega)/dt = (F2 - F1) r - T_L - T_friction
(eq. 14), muscle tensions from the static force surface plus damping (eqs. 1-5), pressures
from the valve flows (ISO 6358, eq. 6) and the muscle volumes (eqs. 7-9).</p>
<p>Generated by pam-casadi {__version__} from the CasADi functions of the model (parameter set:
{preset}). Model Exchange uses the importer's integrator; Co-Simulation integrates with
fixed-step classical RK4 of <code>cs_step_s</code> (default {cs_step_s:g} s), the last step of
each communication interval shortened to end on it.</p>
<h2>Inputs, outputs and states</h2><table border="1">{head}
{rows(signals)}</table>
<h2>Parameters</h2><table border="1">{head}
{rows(parameters)}</table>
<h2>Limits</h2><ul>
<li>Valve codes outside -1, 0, +1 are rejected (fmi2Error), never clamped.</li>
<li><code>valve_delay_s</code> must stay 0: the valves act at once (model a transport delay in
the importing tool). <code>hysteresis_n</code> is not used by this 4-state model.</li>
<li>No directional derivatives, no FMU state save/restore, no event indicators (the valve
codes are the only discontinuities; the importer handles them as input events).</li>
<li>The binary is built for the platform it was exported on (binaries/linux64); the C sources
in sources/ build it elsewhere.</li></ul>
</body></html>
"""


def compiler() -> list[str]:
    """The C compiler command: ``$CC`` (may carry flags), else gcc, else cc.

    Raises
    ------
    PamError
        If none is found.
    """
    cc = os.environ.get("CC")
    if cc:
        cmd = shlex.split(cc)
        if shutil.which(cmd[0]) is None:
            raise PamError(f"C compiler $CC={cc!r} not found; the FMU's binary is built at "
                           "export time (install gcc or set CC)")
        return cmd
    for name in ("gcc", "cc"):
        if shutil.which(name):
            return [name]
    raise PamError("no C compiler found (gcc, cc or $CC): the FMU's binary is built at "
                   "export time; install gcc or set CC")


def compile_binary(sources_dir: Path | str, out_path: Path | str,
                   cflags: Sequence[str] = ("-O2",)) -> Path:
    """Build the shared library ``out_path`` from the C files in ``sources_dir``.

    ``cc -O2 -fPIC -shared -fvisibility=hidden``: only the fmi2 functions are exported.
    """
    cmd = compiler() + list(cflags) + [
        "-fPIC", "-shared", "-fvisibility=hidden", "-I", str(sources_dir), "-o", str(out_path),
        str(Path(sources_dir) / WRAPPER), str(Path(sources_dir) / f"{GENERATED}.c"), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise PamError(f"compiling the FMU binary failed ({' '.join(cmd)}):\n"
                       f"{res.stderr[-3000:]}")
    return Path(out_path)


def _check_options(params: ParameterSet, fmi: str | int, kind: str, cs_step_s: float) -> None:
    """Refuse an FMI version, kind, step or valve delay the FMU cannot have."""
    if str(fmi) not in ("2", "2.0"):
        raise PamError(f"--fmi {fmi}: only FMI 2.0 is exported (FMI 3.0 is not supported)")
    if kind not in KINDS:
        raise PamError(f"--kind {kind!r}: choose one of {', '.join(KINDS)}")
    if not (np.isfinite(cs_step_s) and cs_step_s > 0):
        raise PamError(f"--cs-step must be a positive number of seconds, got {cs_step_s}")
    if params["valve_delay_s"] != 0:
        raise PamError(f"valve_delay_s = {params['valve_delay_s']:g} s: the FMU applies valve "
                       "commands at once; export with valve_delay_s = 0 and model the delay "
                       "in the importing tool")


def _write_tree(folder: Path, params: ParameterSet, kind: str, cs_step_s: float) -> list[str]:
    """Write the FMU's files under ``folder``; returns the archive names, in order."""
    functions = fmu_functions()
    source, header = generate_c(functions, GENERATED)
    wrapper = template_file(WRAPPER).read_text()
    variables = fmu_variables(params, cs_step_s)
    digest = hashlib.md5("\0".join([source, wrapper, kind, _fmt(cs_step_s)]
                                   + [_fmt(v) for v in params.vector()]).encode()).hexdigest()
    guid = "{%s-%s-%s-%s-%s}" % (digest[:8], digest[8:12], digest[12:16], digest[16:20],
                                 digest[20:])
    src = folder / "sources"
    for sub in ("sources", "binaries/linux64", "documentation"):
        (folder / sub).mkdir(parents=True)
    texts = {f"{GENERATED}.c": source, f"{GENERATED}.h": header, WRAPPER: wrapper,
             "pam_fmu_config.h": config_header(variables, functions, kind, guid),
             "LICENSE_FMI_HEADERS.txt": template_file(FMI_VENDOR, "LICENSE.txt").read_text()}
    texts.update({h: template_file(FMI_VENDOR, h).read_text() for h in FMI_HEADERS})
    for name, text in texts.items():
        (src / name).write_text(text)
    (folder / "modelDescription.xml").write_text(
        model_description(variables, kind, guid, [WRAPPER, f"{GENERATED}.c"]))
    (folder / "documentation" / "index.html").write_text(
        documentation_html(variables, params, cs_step_s))
    compile_binary(src, folder / "binaries" / "linux64" / f"{MODEL_IDENTIFIER}.so")
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def export_fmu(path: Path | str, params: ParameterSet, fmi: str | int = "2", kind: str = "both",
               cs_step_s: float = 1e-4, force: bool = False) -> Path:
    """Write an FMI 2.0 FMU of the actuator (``pam export-fmu``).

    The archive holds ``modelDescription.xml``, ``sources/`` (CasADi's C of the model's
    functions, the FMI wrapper, the FMI headers), ``binaries/linux64/pam_actuator.so``
    (built here with ``$CC`` or gcc) and ``documentation/index.html``. It is written to a
    temporary file and renamed, so a failure leaves nothing half-written. Each stage is an
    INFO record of this module's logger (``pam_casadi.fmu``).

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file; refused if it exists, unless ``force``.
    params : ParameterSet
        Start values of the tunable parameters (``valve_delay_s`` must be 0).
    fmi : {"2"}
        FMI version (only 2.0).
    kind : {"me", "cs", "both"}
        Model Exchange, Co-Simulation or both in one FMU.
    cs_step_s : float
        Default RK4 step of Co-Simulation [s] (the parameter ``cs_step_s``).

    Returns
    -------
    Path
    """
    _check_options(params, fmi, kind, cs_step_s)
    path = check_writable(path, force)
    compiler()  # fail before the work if there is none
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "fmu"
        _log.info("generating C of pam_ode, pam_outputs, pam_step and compiling %s.so",
                  MODEL_IDENTIFIER)
        names = _write_tree(tree, params, kind, float(cs_step_s))
        fd, part = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
                for name in names:
                    zf.write(tree / name, name)
            os.chmod(part, 0o644)
            os.replace(part, path)
        except BaseException:
            if os.path.exists(part):
                os.unlink(part)
            raise
    _log.info("wrote %s (FMI 2.0, %s, %d tunable parameters)", path, kind, len(NAMES))
    return path


def input_table(schedule: ValveSchedule, t_end: float) -> NDArray[np.void]:
    """A valve schedule as the structured input table FMI clients take (FMPy's ``input=``):
    columns ``time, valve1, valve2``, the time row repeated at each switch so that the codes
    step there (held from each row to the next), the last row at ``t_end``."""
    rows: list[tuple[float, int, int]] = []
    codes = (0, 0)
    for t, c1, c2 in zip(schedule.t_s, schedule.valve1, schedule.valve2):
        if t > 0:
            rows.append((t, *codes))
        codes = (int(c1), int(c2))
        rows.append((t, *codes))
    rows.append((max(t_end, rows[-1][0]), *codes))
    return np.array(rows, dtype=[("time", float), ("valve1", np.int32), ("valve2", np.int32)])

