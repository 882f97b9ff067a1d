/* pam-casadi: FMI 2.0 wrapper (Model Exchange and Co-Simulation) of the PAM actuator.
 *
 * The physics is not here: it is CasADi's generated C of the model's own functions
 * (pam_fmu_model.c, written by pam_casadi.fmu.export_fmu):
 *   pam_ode(x[4], u[2], p[NP]) -> dx[4]        pam_casadi.actuator.build_model().ode
 *   pam_outputs(x[4], p[NP]) -> y[7]          build_model().outputs
 *   pam_step(x[4], u[2], p[NP], dt) -> x[4]   pam_casadi.simulate.rk4_step_function(1)
 * pam_fmu_config.h (also generated) holds the value references, start values and names.
 *
 * Value references. Real: PAM_VR_X.. states theta [rad], omega [rad/s], p1, p2 [Pa abs];
 * PAM_VR_DX.. their derivatives; PAM_VR_Y.. outputs theta_deg, p1_kpa, p2_kpa, force1_n,
 * force2_n and locals k1, k2; PAM_VR_P.. the model parameters (tunable); PAM_VR_INIT..
 * theta0_deg, p1_0_kpa, p2_0_kpa (fixed: the initial state); PAM_VR_CS_STEP cs_step_s.
 * Integer: 0 valve1, 1 valve2 (inputs, -1 exhaust, 0 hold, +1 fill; anything else is
 * rejected with fmi2Error, never clamped).
 *
 * Co-Simulation: fmi2DoStep splits the communication step into whole RK4 steps of
 * cs_step_s, the last one shortened to end on the communication point.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "pam_fmu_model.h"
#include "pam_fmu_config.h"

enum { MODE_INSTANTIATED, MODE_INIT, MODE_EVENT, MODE_CONTINUOUS, MODE_STEP, MODE_TERMINATED };

typedef struct {
  double r[PAM_NR];
  int valve[2];
  double time;
  int mode, dirty, is_cs, logging_on;
  fmi2CallbackLogger logger;
  fmi2ComponentEnvironment env;
  char name[128];
  const double* arg[PAM_SZ_ARG];
  double* res[PAM_SZ_RES];
  casadi_int iw[PAM_SZ_IW];
  double w[PAM_SZ_W];
} Pam;

static const double REAL_START[PAM_NR] = PAM_REAL_START;
static const char* REAL_NAMES[PAM_NR] = PAM_REAL_NAMES;

/* Log through the environment's logger: errors always, the rest when logging is on. */
static void logmsg(Pam* c, fmi2Status st, const char* cat, const char* fmt, ...) {
  char buf[600], esc[1200];
  size_t i, j = 0;
  va_list ap;
  if (c == NULL || c->logger == NULL || (st < fmi2Error && !c->logging_on)) return;
  va_start(ap, fmt);
  vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  for (i = 0; buf[i] && j + 2 < sizeof esc; ++i) { /* the logger takes a format string */
    if (buf[i] == '%') esc[j++] = '%';
    esc[j++] = buf[i];
  }
  esc[j] = '\0';
  c->logger(c->env, c->name, st, cat, esc);
}

static fmi2Status fail(Pam* c, const char* fmt, const char* what, double value) {
  logmsg(c, fmi2Error, "logStatusError", fmt, what, value);
  return fmi2Error;
}

/* The initial state from the initial-state parameters (true gauge pressures). */
static void initial_state(Pam* c) {
  double* x = c->r + PAM_VR_X;
  const double pa = c->r[PAM_VR_P + PAM_I_P_ATM];
  x[0] = c->r[PAM_VR_INIT] * 3.14159265358979323846 / 180.0;
  x[1] = 0.0;
  x[2] = pa + 1e3 * c->r[PAM_VR_INIT + 1];
  x[3] = pa + 1e3 * c->r[PAM_VR_INIT + 2];
  c->dirty = 1;
}

static int before_run(const Pam* c) { return c->mode == MODE_INSTANTIATED || c->mode == MODE_INIT; }

/* Derivatives and outputs at the current state, inputs and parameters. */
static fmi2Status evaluate(Pam* c) {
  double u[2];
  int i;
  if (!c->dirty) return fmi2OK;
  if (before_run(c)) initial_state(c);
  u[0] = c->valve[0];
  u[1] = c->valve[1];
  c->arg[0] = c->r + PAM_VR_X;
  c->arg[1] = u;
  c->arg[2] = c->r + PAM_VR_P;
  c->res[0] = c->r + PAM_VR_DX;
  if (pam_ode(c->arg, c->res, c->iw, c->w, 0)) return fail(c, "%s failed (%g)", "pam_ode", 0);
  c->arg[1] = c->r + PAM_VR_P;
  c->res[0] = c->r + PAM_VR_Y;
  if (pam_outputs(c->arg, c->res, c->iw, c->w, 0))
    return fail(c, "%s failed (%g)", "pam_outputs", 0);
  for (i = 0; i < PAM_NX; ++i)
    if (!isfinite(c->r[PAM_VR_DX + i]))
      return fail(c, "d(%s)/dt is not finite (%g) at this state: the pressures left the "
                  "physical range", REAL_NAMES[PAM_VR_X + i], c->r[PAM_VR_DX + i]);
  c->dirty = 0;
  return fmi2OK;
}

/* One RK4 step of dt with the current inputs. */
static fmi2Status rk4_step(Pam* c, double dt) {
  double u[2] = {c->valve[0], c->valve[1]}, xn[PAM_NX];
  int i;
  c->arg[0] = c->r + PAM_VR_X;
  c->arg[1] = u;
  c->arg[2] = c->r + PAM_VR_P;
  c->arg[3] = &dt;
  c->res[0] = xn;
  if (pam_step(c->arg, c->res, c->iw, c->w, 0)) return fail(c, "%s failed (%g)", "pam_step", dt);
  for (i = 0; i < PAM_NX; ++i) {
    if (!isfinite(xn[i]))
      return fail(c, "%s is not finite after an RK4 step of %g s", REAL_NAMES[PAM_VR_X + i], dt);
    c->r[PAM_VR_X + i] = xn[i];
  }
  c->dirty = 1;
  return fmi2OK;
}

static fmi2Status set_mode(fmi2Component c, int mode) {
  ((Pam*)c)->mode = mode;
  return fmi2OK;
}

/* Back to the state after fmi2Instantiate: start values, valves on hold. */
static void start_values(Pam* c) {
  memcpy(c->r, REAL_START, sizeof c->r);
  c->valve[0] = c->valve[1] = 0;
  c->mode = MODE_INSTANTIATED;
  c->dirty = 1;
}

/* -- common functions --------------------------------------------------------------- */
const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
  (void)n;
  (void)cats;
  ((Pam*)c)->logging_on = on;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible,
                              fmi2Boolean logging_on) {
  Pam* c;
  (void)res;
  (void)visible;
  c = (Pam*)calloc(1, sizeof(Pam));
  if (c == NULL) return NULL;
  c->logger = cb ? cb->logger : NULL;
  c->env = cb ? cb->componentEnvironment : NULL;
  snprintf(c->name, sizeof c->name, "%s", name ? name : "pam");
  c->logging_on = logging_on;
  if (guid == NULL || strcmp(guid, PAM_GUID) != 0) {
    logmsg(c, fmi2Error, "logStatusError", "GUID %s does not match this binary's %s",
           guid ? guid : "(null)", PAM_GUID);
    free(c);
    return NULL;
  }
  if ((type == fmi2ModelExchange && !PAM_HAS_ME) || (type == fmi2CoSimulation && !PAM_HAS_CS)) {
    logmsg(c, fmi2Error, "logStatusError", "this FMU was exported without %s",
           type == fmi2ModelExchange ? "Model Exchange" : "Co-Simulation");
    free(c);
    return NULL;
  }
  c->is_cs = type == fmi2CoSimulation;
  start_values(c);
  return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
  (void)tol_defined;
  (void)tol;
  (void)stop_defined;
  (void)stop;
  ((Pam*)c)->time = start;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return set_mode(c, MODE_INIT); }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  Pam* m = (Pam*)c;
  int i;
  initial_state(m);
  for (i = 2; i < 4; ++i)
    if (!(m->r[PAM_VR_X + i] > 0))
      return fail(m, "initial %s = %g Pa is not above vacuum", REAL_NAMES[PAM_VR_X + i],
                  m->r[PAM_VR_X + i]);
  m->mode = m->is_cs ? MODE_STEP : MODE_EVENT;
  return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { return set_mode(c, MODE_TERMINATED); }

fmi2Status fmi2Reset(fmi2Component c) {
  start_values((Pam*)c);
  return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
  Pam* m = (Pam*)c;
  size_t i;
  for (i = 0; i < n; ++i)
    if (vr[i] >= PAM_NR) return fail(m, "no Real variable with value reference %s%g", "", vr[i]);
  if (evaluate(m) != fmi2OK) return fmi2Error;
  for (i = 0; i < n; ++i) v[i] = m->r[vr[i]];
  return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
  Pam* m = (Pam*)c;
  size_t i;
  for (i = 0; i < n; ++i) {
    if (vr[i] > 1) return fail(m, "no Integer variable with value reference %s%g", "", vr[i]);
    v[i] = m->valve[vr[i]];
  }
  return fmi2OK;
}

/* Check every value before setting any: a rejected call changes nothing. */
static fmi2Status check_real(Pam* m, fmi2ValueReference vr, double value) {
  const char* name;
  if (vr >= PAM_NR) return fail(m, "no Real variable with value reference %s%g", "", vr);
  name = REAL_NAMES[vr];
  if (vr < PAM_VR_P) return fail(m, "%s is not settable (it is calculated); got %g", name, value);
  if (vr >= PAM_VR_INIT && !before_run(m))
    return fail(m, "%s is a fixed parameter: set it before initialization (got %g)", name, value);
  if (!isfinite(value)) return fail(m, "%s must be finite, got %g", name, value);
  if (vr == PAM_VR_P + PAM_I_VALVE_DELAY && value != 0.0)
    return fail(m, "%s must be 0 in the FMU (model the valve delay in the importing tool), "
                "got %g", name, value);
  if (vr == PAM_VR_CS_STEP && !(value > 0))
    return fail(m, "%s must be positive, got %g", name, value);
  return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
  Pam* m = (Pam*)c;
  size_t i;
  for (i = 0; i < n; ++i)
    if (check_real(m, vr[i], v[i]) != fmi2OK) return fmi2Error;
  for (i = 0; i < n; ++i) m->r[vr[i]] = v[i];
  m->dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
  Pam* m = (Pam*)c;
  size_t i;
  for (i = 0; i < n; ++i) {
    if (vr[i] > 1) return fail(m, "no Integer variable with value reference %s%g", "", vr[i]);
    if (v[i] < -1 || v[i] > 1) {
      logmsg(m, fmi2Error, "logStatusError",
             "valve%u = %d rejected: a valve code is -1 (exhaust), 0 (hold) or +1 (fill)",
             (unsigned)vr[i] + 1, (int)v[i]);
      return fmi2Error;
    }
  }
  for (i = 0; i < n; ++i) m->valve[vr[i]] = v[i];
  m->dirty = 1;
  return fmi2OK;
}

/* No Boolean or String variables: only empty calls succeed. */
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
  (void)vr;
  (void)v;
  return n ? fail((Pam*)c, "no Boolean variables%s (%g)", "", n) : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
  (void)vr;
  (void)v;
  return n ? fail((Pam*)c, "no String variables%s (%g)", "", n) : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
  (void)vr;
  (void)v;
  return n ? fail((Pam*)c, "no Boolean variables%s (%g)", "", n) : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
  (void)vr;
  (void)v;
  return n ? fail((Pam*)c, "no String variables%s (%g)", "", n) : fmi2OK;
}

/* Capabilities not provided (declared false in modelDescription.xml). */
static fmi2Status unsupported(fmi2Component c, const char* what) {
  return fail((Pam*)c, "%s is not supported by this FMU%g", what, 0);
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) {
  (void)s;
  return unsupported(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
  (void)s;
  return unsupported(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) {
  (void)s;
  return unsupported(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n) {
  (void)s;
  (void)n;
  return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
  (void)s;
  (void)b;
  (void)n;
  return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) {
  (void)s;
  (void)b;
  (void)n;
  return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
  (void)u;
  (void)nu;
  (void)z;
  (void)nz;
  (void)dv;
  (void)dz;
  return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* -- Model Exchange --------------------------------------------------------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return set_mode(c, MODE_EVENT); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info) {
  (void)c;
  info->newDiscreteStatesNeeded = fmi2False;
  info->terminateSimulation = fmi2False;
  info->nominalsOfContinuousStatesChanged = fmi2False;
  info->valuesOfContinuousStatesChanged = fmi2False;
  info->nextEventTimeDefined = fmi2False;
  info->nextEventTime = 0.0;
  return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
  return set_mode(c, MODE_CONTINUOUS);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set_prior,
                                       fmi2Boolean* enter_event_mode, fmi2Boolean* terminate) {
  (void)c;
  (void)no_set_prior;
  *enter_event_mode = fmi2False;
  *terminate = fmi2False;
  return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
  ((Pam*)c)->time = t;
  return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
  Pam* m = (Pam*)c;
  if (nx != PAM_NX) return fail(m, "%s: expected 4 states, got %g", "fmi2SetContinuousStates", nx);
  memcpy(m->r + PAM_VR_X, x, sizeof(double) * PAM_NX);
  m->dirty = 1;
  return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
  Pam* m = (Pam*)c;
  if (nx != PAM_NX) return fail(m, "%s: expected 4 states, got %g", "fmi2GetDerivatives", nx);
  if (evaluate(m) != fmi2OK) return fmi2Error;
  memcpy(dx, m->r + PAM_VR_DX, sizeof(double) * PAM_NX);
  return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
  (void)z;
  return nz ? fail((Pam*)c, "no event indicators%s (%g asked)", "", nz) : fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  Pam* m = (Pam*)c;
  if (nx != PAM_NX) return fail(m, "%s: expected 4 states, got %g", "fmi2GetContinuousStates", nx);
  if (before_run(m)) initial_state(m);
  memcpy(x, m->r + PAM_VR_X, sizeof(double) * PAM_NX);
  return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  static const double nominal[PAM_NX] = PAM_X_NOMINAL;
  Pam* m = (Pam*)c;
  if (nx != PAM_NX) return fail(m, "%s: expected 4 states, got %g", "fmi2GetNominals", nx);
  memcpy(x, nominal, sizeof nominal);
  return fmi2OK;
}

/* -- Co-Simulation ---------------------------------------------------------------------- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
  (void)vr;
  (void)n;
  (void)order;
  (void)v;
  return unsupported(c, "fmi2SetRealInputDerivatives (no Real inputs)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
  (void)vr;
  (void)n;
  (void)order;
  (void)v;
  return unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* Advance h: whole RK4 steps of cs_step_s, the last one shortened to end at t + h. */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
  Pam* m = (Pam*)c;
  const double step = m->r[PAM_VR_CS_STEP];
  double n_full, rest;
  long k;
  (void)no_set_prior;
  if (!(h >= 0)) return fail(m, "%s: negative communication step %g", "fmi2DoStep", h);
  n_full = floor(h / step * (1.0 + 1e-12));
  rest = h - n_full * step;
  for (k = 0; k < (long)n_full; ++k)
    if (rk4_step(m, step) != fmi2OK) return fmi2Error;
  if (rest > 1e-9 * step && rk4_step(m, rest) != fmi2OK) return fmi2Error;
  m->time = t + h;
  return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) {
  (void)s;
  (void)v;
  return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) {
  if (s == fmi2LastSuccessfulTime) {
    *v = ((Pam*)c)->time;
    return fmi2OK;
  }
  return unsupported(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v) {
  (void)s;
  (void)v;
  return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v) {
  (void)s;
  (void)v;
  return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v) {
  (void)s;
  (void)v;
  return unsupported(c, "fmi2GetStringStatus");
}
