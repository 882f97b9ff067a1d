/* pam_mpc.c: the controller step (see pam_mpc.h).
 * Mirrors mpc/controller.py (Controller.make_step, scheme "rti"), mpc/rti.py
 * (RtiOCP.condensed_qp and solve) and mpc/rounding.py (SumUpRounding): the QP is
 * condensed here from the stage functions of pam_mpc_gen.c and solved by the dense
 * interior-point method below. No dynamic memory: everything lives in pam_mpc_mem. */
#include <math.h>
#include <string.h>
#ifdef PAM_MPC_TRACE
#include <stdio.h>
#endif
#include "pam_mpc.h"

#define NV PAM_MPC_NV
#define NC PAM_MPC_NC
#define N PAM_MPC_N
#define BIG 1e20

#define NSUM PAM_MPC_NSUM
/* (i, j), i >= j, of the packed lower triangle (columns one after the other) */
#define HIDX(i, j) ((j) * NV - (j) * ((j) - 1) / 2 + (i) - (j))
#include "pam_mpc_data.h"
static const double D_NOM[PAM_MPC_ND] = PAM_MPC_D_INIT;
static const double PI = 3.14159265358979323846;
static const double ZERO[4 * N] = {0.0};  /* u_bar = NULL: all valves holding */
static const double HOLD[6] = {0.0, 1.0, 0.0, 0.0, 1.0, 0.0};

long pam_mpc_mem_size(void) { return (long)sizeof(pam_mpc_mem); }

static void weights_of(const double codes[2], double w[6]) {
  int v;
  for (v = 0; v < 2; ++v) {
    double c = codes[v];
    w[3 * v] = c * (c + 1) / 2;
    w[3 * v + 1] = 1 - c * c;
    w[3 * v + 2] = c * (c - 1) / 2;
  }
}

void pam_mpc_init(pam_mpc_mem* mem) {
  memset(mem, 0, sizeof *mem);
  weights_of(mem->codes, mem->w_prev);
  memcpy(mem->d, D_NOM, sizeof mem->d);
  mem->delay_s = PAM_MPC_DELAY_S;
}

int pam_mpc_set_delay(pam_mpc_mem* m, double delay_s) {
  if (!(delay_s >= 0 && delay_s <= PAM_MPC_DELAY_MAX_S)) return 1;
  m->delay_s = delay_s;
  return 0;
}

/* Cholesky of the n x n column-major k in place (lower); 0 on success */
static int chol(double* k, int n) {
  int i, j, l;
  for (j = 0; j < n; ++j) {
    double d = k[j + n * j];
    for (l = 0; l < j; ++l) d -= k[j + n * l] * k[j + n * l];
    if (!(d > 0)) return 1;
    d = sqrt(d);
    k[j + n * j] = d;
    for (i = j + 1; i < n; ++i) {
      double v = k[i + n * j];
      for (l = 0; l < j; ++l) v -= k[i + n * l] * k[j + n * l];
      k[i + n * j] = v / d;
    }
  }
  return 0;
}

static void chol_solve(const double* k, int n, double* b) {
  int i, l;
  for (i = 0; i < n; ++i) {
    double v = b[i];
    for (l = 0; l < i; ++l) v -= k[i + n * l] * b[l];
    b[i] = v / k[i + n * i];
  }
  for (i = n - 1; i >= 0; --i) {
    double v = b[i];
    for (l = i + 1; l < n; ++l) v -= k[l + n * i] * b[l];
    b[i] = v / k[i + n * i];
  }
}

/* The QP's general rows (mpc/rti.py's "a", never stored dense): row r < NSUM is
 * fill + exhaust of block r / 2, valve r % 2 (variables 2r, 2r + 1); row NSUM + q is row
 * STATE_ROW[q / N] of G_(q % N), its first NCOL[q % N] columns kept in gs. */
static const double* g_row(const pam_mpc_mem* m, int r, int* n) {
  int q = r - NSUM, k = q % N;
  *n = NCOL[k];
  return m->gs + GOFF[k] + q / N;  /* stride 3 */
}

static double row_dot(const pam_mpc_mem* m, int r, const double* x) {
  const double* c;
  double v = 0;
  int j, n;
  if (r < NSUM) return x[2 * r] + x[2 * r + 1];
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) v += c[3 * j] * x[j];
  return v;
}

static void row_axpy(const pam_mpc_mem* m, int r, double t, double* y) {
  const double* c;
  int j, n;
  if (r < NSUM) {
    y[2 * r] += t;
    y[2 * r + 1] += t;
    return;
  }
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) y[j] += t * c[3 * j];
}

/* k += t c c' (lower triangle only) */
static void row_outer(pam_mpc_mem* m, int r, double t) {
  const double* c;
  int i, j, n;
  if (r < NSUM) {
    m->k[2 * r + NV * 2 * r] += t;
    m->k[2 * r + 1 + NV * 2 * r] += t;
    m->k[2 * r + 1 + NV * (2 * r + 1)] += t;
    return;
  }
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) {
    double tj = t * c[3 * j];
    if (tj == 0.0) continue;
    for (i = j; i < n; ++i) m->k[i + NV * j] += tj * c[3 * i];
  }
}

static double row_max(const pam_mpc_mem* m, int r) {
  const double* c;
  double v = 1.0;
  int j, n;
  if (r < NSUM) return 1.0;
  c = g_row(m, r, &n);
  for (j = 0; j < n; ++j) if (fabs(c[3 * j]) > v) v = fabs(c[3 * j]);
  return v;
}

/* value of constraint i at x: sign * (row or variable) */
static double con_value(const pam_mpc_mem* m, int i, const double* x) {
  int r = m->con_row[i];
  if (r < 0) return m->con_scale[i] * x[-1 - r];
  return m->con_scale[i] * row_dot(m, r, x);
}

/* the step (dx, ds, dz) for the complementarity right-hand side rc (in ds on entry) */
static void ip_direction(pam_mpc_mem* m, int nc, double* dx, double* ds, double* dz) {
  int i, j;
  for (j = 0; j < NV; ++j) m->rhs[j] = m->fixed[j] ? 0.0 : -m->rd[j];
  for (i = 0; i < nc; ++i) {  /* rhs += C' S^-1 (rc - Z rp) */
    double t = (ds[i] - m->z[i] * m->rp[i]) / m->s[i] * m->con_scale[i];
    int r = m->con_row[i];
    if (r < 0) { m->rhs[-1 - r] += t; continue; }
    row_axpy(m, r, t, m->rhs);
  }
  for (j = 0; j < NV; ++j) if (m->fixed[j]) m->rhs[j] = 0.0;
  memcpy(dx, m->rhs, sizeof(double) * NV);
  chol_solve(m->k, NV, dx);
  for (i = 0; i < nc; ++i) {
    double rc = ds[i];
    ds[i] = con_value(m, i, dx) + m->rp[i];
    dz[i] = (rc - m->z[i] * ds[i]) / m->s[i];
  }
}

static double max_step(int nc, const double* v, const double* dv) {
  double a = 1.0;
  int i;
  for (i = 0; i < nc; ++i) if (dv[i] < 0 && -v[i] / dv[i] < a) a = -v[i] / dv[i];
  return a;
}

/* k = h + C' (Z/S) C + shift I, fixed variables eliminated (lower triangle) */
static int build_k(pam_mpc_mem* m, int nc, double shift) {
  int i, j, l;
  for (j = 0; j < NV; ++j)  /* the lower triangle: all that chol reads */
    for (i = j; i < NV; ++i) m->k[i + NV * j] = m->h[HIDX(i, j)];
  for (j = 0; j < NV; ++j) m->k[j * (NV + 1)] += shift;
  for (i = 0; i < nc; ++i) {
    int r = m->con_row[i];
    double t = m->z[i] / m->s[i] * m->con_scale[i] * m->con_scale[i];
    if (r < 0) { m->k[(-1 - r) * (NV + 1)] += t; continue; }
    row_outer(m, r, t);
  }
  for (j = 0; j < NV; ++j) {
    if (!m->fixed[j]) continue;
    for (l = 0; l < NV; ++l) m->k[j + NV * l] = m->k[l + NV * j] = 0.0;
    m->k[j * (NV + 1)] = 1.0;
  }
  return 0;
}

/* min 1/2 du'h du + g'du, lbx <= du <= ubx, the fill + exhaust rows and the first nxrow
 * state-bound sides of xrow; primal-dual interior point (Mehrotra). 0 on success, du in
 * m->du. */
static int qp_solve(pam_mpc_mem* m, int nxrow) {
  int i, j, l, it, nc = 0, stalled;
  double gmax = 0;
  for (j = 0; j < NV; ++j) {
    m->fixed[j] = m->ubx[j] - m->lbx[j] < 1e-12;
    m->du[j] = m->fixed[j] ? m->lbx[j] : 0.0;
    if (!(fabs(m->g[j]) <= gmax)) gmax = fabs(m->g[j]);
    if (m->fixed[j]) continue;
    if (m->lbx[j] > -BIG) { m->con_row[nc] = -1 - j; m->con_scale[nc] = 1; m->bnd[nc++] = m->lbx[j]; }
    if (m->ubx[j] < BIG) { m->con_row[nc] = -1 - j; m->con_scale[nc] = -1; m->bnd[nc++] = -m->ubx[j]; }
  }
  if (!isfinite(gmax)) return 2;
  for (i = 0; i < NSUM; ++i) {  /* fill + exhaust <= ub_sum */
    m->con_row[nc] = i; m->con_scale[nc] = -1; m->bnd[nc++] = -m->ub_sum[i];
  }
  for (i = 0; i < nxrow; ++i) {  /* the state-bound sides taken in, scaled to a largest
                                    coefficient of 1 (pressure rows: Pa) */
    int r = m->xrow[i] / 2, q = r - NSUM;
    double sc = row_max(m, r);
    m->con_row[nc] = r;
    if (m->xrow[i] % 2 == 0) { m->con_scale[nc] = 1 / sc; m->bnd[nc++] = m->lbs[q] / sc; }
    else { m->con_scale[nc] = -1 / sc; m->bnd[nc++] = -m->ubs[q] / sc; }
  }
  for (i = 0; i < nc; ++i) {
    double r = con_value(m, i, m->du) - m->bnd[i];
    m->s[i] = r > 0.1 ? r : 0.1;
    m->z[i] = 1.0;
  }
  double mu_prev = BIG;
  for (it = 0; it < PAM_MPC_QP_MAX_ITER; ++it) {
    double mu = 0, res_d = 0, res_p = 0, a_aff, mu_aff = 0, sigma, alpha;
    /* residuals: rd = h du + g - C'z, rp = C du - b - s */
    for (j = 0; j < NV; ++j) {
      double v = m->g[j];
      for (l = 0; l < NV; ++l) v += m->h[l >= j ? HIDX(l, j) : HIDX(j, l)] * m->du[l];
      m->rd[j] = v;
    }
    for (i = 0; i < nc; ++i) {
      int r = m->con_row[i];
      double t = m->con_scale[i] * m->z[i];
      m->rp[i] = con_value(m, i, m->du) - m->bnd[i] - m->s[i];
      if (fabs(m->rp[i]) > res_p) res_p = fabs(m->rp[i]);
      mu += m->s[i] * m->z[i];
      if (r < 0) { m->rd[-1 - r] -= t; continue; }
      row_axpy(m, r, -t, m->rd);
    }
    for (j = 0; j < NV; ++j) if (!m->fixed[j] && fabs(m->rd[j]) > res_d) res_d = fabs(m->rd[j]);
    mu = nc > 0 ? mu / nc : 0.0;
    m->qp_iterations = it;
#ifdef PAM_MPC_TRACE
    fprintf(stderr, "it %d nc %d res_d %.3e res_p %.3e mu %.3e\n", it, nc, res_d, res_p, mu);
#endif
    if (!(res_d <= 1e-10 * (1.0 + gmax)) || !(res_p <= 1e-10) || !(mu <= 1e-14)) {
      if (!isfinite(res_d + res_p + mu)) return 2;
    } else {
      return 0;
    }
    build_k(m, nc, 0.0);
    if (chol(m->k, NV)) {
      /* rounding in the large z/s terms near the end (cancellation in the rows' outer
       * products): shift the diagonal by a little of its largest entry and retry; if that
       * fails too, accept an iterate that is already accurate to 1e-8 */
      double dmax = 0, shift;
      int tries;
      build_k(m, nc, 0.0);
      for (j = 0; j < NV; ++j) if (m->k[j * (NV + 1)] > dmax) dmax = m->k[j * (NV + 1)];
      for (tries = 0, shift = 1e-14 * dmax; tries < 3; ++tries, shift *= 1e3)
        if (!build_k(m, nc, shift) && !chol(m->k, NV)) break;
      if (tries == 3)
        return res_d <= 1e-8 * (1.0 + gmax) && res_p <= 1e-8 && mu <= 1e-10 ? 0 : 3;
    }
    /* predictor */
    for (i = 0; i < nc; ++i) m->dsa[i] = -m->s[i] * m->z[i];
    ip_direction(m, nc, m->dxa, m->dsa, m->dza);
    a_aff = max_step(nc, m->s, m->dsa);
    {
      double az = max_step(nc, m->z, m->dza);
      if (az < a_aff) a_aff = az;
    }
    for (i = 0; i < nc; ++i) mu_aff += (m->s[i] + a_aff * m->dsa[i]) * (m->z[i] + a_aff * m->dza[i]);
    mu_aff /= nc > 0 ? nc : 1;
    sigma = mu > 0 ? pow(mu_aff / mu, 3) : 0.0;
    /* Mehrotra's corrector can cycle on degenerate QPs (seen: mu alternating near 1e-3
     * with converged residuals); after a step that did not halve mu, take the first-order
     * centred step instead (sigma >= 0.3), which makes steady progress */
    stalled = mu > 0.5 * mu_prev;
    mu_prev = mu;
    if (stalled && sigma < 0.3) sigma = 0.3;
    /* corrector */
    for (i = 0; i < nc; ++i)
      m->ds[i] = -m->s[i] * m->z[i] - (stalled ? 0.0 : m->dsa[i] * m->dza[i]) + sigma * mu;
    ip_direction(m, nc, m->dx, m->ds, m->dz);
    alpha = max_step(nc, m->s, m->ds);
    {
      double az = max_step(nc, m->z, m->dz);
      if (az < alpha) alpha = az;
    }
    alpha = alpha < 1.0 ? 0.995 * alpha : 1.0;
    for (j = 0; j < NV; ++j) m->du[j] += alpha * m->dx[j];
    for (i = 0; i < nc; ++i) {
      m->s[i] += alpha * m->ds[i];
      m->z[i] += alpha * m->dz[i];
    }
  }
  return 1;
}

/* h += s c c' over the first n variables (lower triangle), g += s r c */
static void add_residual(pam_mpc_mem* m, const double* c, int n, double r, double s) {
  int i, j;
  for (j = 0; j < n; ++j) {
    double sj = s * c[j];
    m->g[j] += sj * r;
    if (sj == 0.0) continue;
    for (i = j; i < n; ++i) m->h[HIDX(i, j)] += sj * c[i];
  }
}

/* the Gauss-Newton terms of residuals r[nr] with Jacobian dr (nr x 4) at x_k: J = dr G */
static void add_residuals(pam_mpc_mem* m, const double* r, const double* dr, int nr, int n) {
  double c[NV];
  int q, i, j;
  for (q = 0; q < nr; ++q) {
    for (j = 0; j < n; ++j) {
      double v = 0;
      for (i = 0; i < 4; ++i) v += dr[q + nr * i] * m->gk[i + 4 * j];
      c[j] = v;
    }
    add_residual(m, c, n, r[q], 2.0);
  }
}

static int call(int (*f)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int),
                pam_mpc_mem* m, const double* a0, const double* a1, const double* a2,
                const double* a3, double* r0, double* r1, double* r2, double* r3) {
  m->arg[0] = a0; m->arg[1] = a1; m->arg[2] = a2; m->arg[3] = a3;
  m->res[0] = r0; m->res[1] = r1; m->res[2] = r2; m->res[3] = r3;
  return f(m->arg, m->res, m->iw, m->w, 0);
}

/* One interval of the condensing: the cost terms at x_k (G_(k-1) in gk), then x_(k+1)
 * and G_k = A_k G_(k-1) + B_k E_k in gk, its state rows into gs. Returns 0 on success. */
static int condense_interval(pam_mpc_mem* m, int k, double* x, const double* uk,
                             const double* ref) {
  double r[PAM_MPC_NR], dr[4 * PAM_MPC_NR], dax[4], dau[4], xn[4], a[16], b[16], col[4];
  int n = k > 0 ? NCOL[k - 1] : 0, o = OWNER[k], i, j, l;
  if (call(pam_mpc_terms, m, x, uk, ref, m->d, r, dr, dax, dau)) return 1;
  add_residuals(m, r, dr, PAM_MPC_NR, n);
  for (j = 0; j < n; ++j)
    for (i = 0; i < 4; ++i) m->g[j] += dax[i] * m->gk[i + 4 * j];
  for (i = 0; i < 4; ++i) m->g[4 * o + i] += dau[i];
  if (call(pam_mpc_stage, m, x, uk, m->d, 0, xn, a, b, 0)) return 1;
  for (j = 0; j < n; ++j) {
    for (i = 0; i < 4; ++i) {
      double v = 0;
      for (l = 0; l < 4; ++l) v += a[i + 4 * l] * m->gk[l + 4 * j];
      col[i] = v;
    }
    memcpy(m->gk + 4 * j, col, sizeof col);
  }
  for (j = 0; j < 4; ++j)
    for (i = 0; i < 4; ++i) m->gk[i + 4 * (4 * o + j)] += b[i + 4 * j];
  for (j = 0; j < NCOL[k]; ++j)
    for (i = 0; i < 3; ++i) m->gs[GOFF[k] + i + 3 * j] = m->gk[STATE_ROW[i] + 4 * j];
  for (i = 0; i < 4; ++i) {
    if (!isfinite(xn[i])) return 1;
    x[i] = m->x_bar[4 * k + i] = xn[i];
  }
  return 0;
}

/* the bounds of the QP: inputs in [0, 1] and fill + exhaust <= 1 for every interval of a
 * block, the state bounds along x_bar (a bound violated there relaxed to it) */
static void qp_bounds(pam_mpc_mem* m, const double* u_bar) {
  int k, i;
  for (i = 0; i < NV; ++i) { m->lbx[i] = -INFINITY; m->ubx[i] = INFINITY; }
  for (i = 0; i < NSUM; ++i) m->ub_sum[i] = INFINITY;
  for (k = 0; k < N; ++k) {
    const double* u = u_bar + 4 * k;
    int o = OWNER[k];
    for (i = 0; i < 4; ++i) {
      if (-u[i] > m->lbx[4 * o + i]) m->lbx[4 * o + i] = -u[i];
      if (1 - u[i] < m->ubx[4 * o + i]) m->ubx[4 * o + i] = 1 - u[i];
    }
    for (i = 0; i < 2; ++i) {
      double v = 1 - u[2 * i] - u[2 * i + 1];
      if (v < m->ub_sum[2 * o + i]) m->ub_sum[2 * o + i] = v;
    }
    for (i = 0; i < 3; ++i) {
      double lo = X_LO[i] - m->x_bar[4 * k + STATE_ROW[i]];
      double hi = X_HI[i] - m->x_bar[4 * k + STATE_ROW[i]];
      m->lbs[i * N + k] = lo < 0 ? lo : 0;
      m->ubs[i * N + k] = hi > 0 ? hi : 0;
    }
  }
  for (i = 0; i < NSUM; ++i) if (m->ub_sum[i] < 0) m->ub_sum[i] = 0;
}

int pam_mpc_qp_data(pam_mpc_mem* m, const double x0[4], double reference_deg,
                    const double w_prev[6], const double* u_bar) {
  double x[4], r[PAM_MPC_NRT], dr[4 * PAM_MPC_NRT], gsw[NV];
  int k, i, j;
  if (!u_bar) u_bar = ZERO;
  memset(m->h, 0, sizeof m->h);
  memset(m->g, 0, sizeof m->g);
  memset(m->gk, 0, sizeof m->gk);
  memcpy(x, x0, sizeof x);
  for (k = 0; k < N; ++k)
    if (condense_interval(m, k, x, u_bar + 4 * k, &reference_deg)) return 4;
  if (call(pam_mpc_terminal, m, x, &reference_deg, 0, 0, r, dr, 0, 0)) return 4;
  add_residuals(m, r, dr, PAM_MPC_NRT, NCOL[N - 1]);
  if (call(pam_mpc_sw_grad, m, u_bar, w_prev, 0, 0, gsw, 0, 0, 0)) return 4;
  for (j = 0; j < NV; ++j) {
    m->g[j] += gsw[j];
    for (i = j; i < NV; ++i) {
      m->h[HIDX(i, j)] += H_SW[i + NV * j];
    }
  }
  qp_bounds(m, u_bar);
  return 0;
}

void pam_mpc_qp_dense(const pam_mpc_mem* m, double* h, double* g, double* a, double* lba,
                      double* uba, double* lbx, double* ubx) {
  double e[NV];
  int r, j;
  for (j = 0; j < NV; ++j)
    for (r = j; r < NV; ++r) h[r + NV * j] = h[j + NV * r] = m->h[HIDX(r, j)];
  memcpy(g, m->g, sizeof m->g);
  memcpy(lbx, m->lbx, sizeof m->lbx);
  memcpy(ubx, m->ubx, sizeof m->ubx);
  for (r = 0; r < NC; ++r) {
    for (j = 0; j < NV; ++j) {
      memset(e, 0, sizeof e);
      e[j] = 1.0;
      a[r + NC * j] = row_dot(m, r, e);
    }
    lba[r] = r < NSUM ? -INFINITY : m->lbs[r - NSUM];
    uba[r] = r < NSUM ? m->ub_sum[r] : m->ubs[r - NSUM];
  }
}

/* the state-bound sides the solution du violates, taken into xrow; -1 when full */
static int add_violated(pam_mpc_mem* m) {
  int r, added = 0;
  for (r = NSUM; r < NC; ++r) {
    double v = row_dot(m, r, m->du), tol = 1e-9 * row_max(m, r);
    int side = v < m->lbs[r - NSUM] - tol ? 0 : (v > m->ubs[r - NSUM] + tol ? 1 : -1), i;
    if (side < 0) continue;
    for (i = 0; i < m->n_xrow; ++i) if (m->xrow[i] == 2 * r + side) break;
    if (i < m->n_xrow) continue;  /* taken in already: the solver's tolerance */
    if (m->n_xrow == PAM_MPC_NXROW) return -1;
    m->xrow[m->n_xrow++] = 2 * r + side;
    added++;
  }
  return added;
}

int pam_mpc_rti(pam_mpc_mem* m, const double x[4], double reference_deg,
                const double w_prev[6], const double* u_bar, double* u_new) {
  int k, i, rc, pass, its = 0;
  if (!u_bar) u_bar = ZERO;
  if (pam_mpc_qp_data(m, x, reference_deg, w_prev, u_bar)) return 4;
  /* the state-bound rows only where the solution without them violates one: a solution
   * of the smaller QP feasible for the whole one is its optimum (convex) */
  m->n_xrow = 0;
  for (pass = 0;; ++pass) {
    rc = qp_solve(m, m->n_xrow);
    its += m->qp_iterations;
    if (rc) break;
    rc = add_violated(m);
    if (rc == 0) break;
    if (rc < 0 || pass == 4) { rc = 7; break; }
    if (pass == 0) m->n_full_qp++;
  }
  m->qp_iterations = its;
  if (rc) return rc;
  for (k = 0; k < N; ++k)
    for (i = 0; i < 4; ++i) {
      double v = u_bar[4 * k + i] + m->du[4 * OWNER[k] + i];
      if (!isfinite(v)) return 6;
      u_new[4 * k + i] = v < 0 ? 0 : (v > 1 ? 1 : v);
    }
  return 0;
}

/* the first interval's mode weights of a relaxed solution, clipped to [0, 1] */
static void first_weights(const double* u, double w[6]) {
  int v;
  for (v = 0; v < 2; ++v) {
    double f = u[2 * v], e = u[2 * v + 1], h = 1 - f - e;
    w[3 * v] = f;
    w[3 * v + 1] = h < 0 ? 0 : (h > 1 ? 1 : h);
    w[3 * v + 2] = e;
  }
}

static int in_deadband(pam_mpc_mem* m, const double x[4], double ref) {
  double band = PAM_MPC_DEADBAND_DEG;
  int inside;
  if (m->holding && m->held_for == ref && PAM_MPC_DEADBAND_EXIT_DEG > band)
    band = PAM_MPC_DEADBAND_EXIT_DEG;
  inside = PAM_MPC_DEADBAND_DEG > 0 && fabs(x[0] * 180.0 / PI - ref) < band &&
           fabs(x[1] * 180.0 / PI) < PAM_MPC_DEADBAND_SPEED_DEG_S;
  m->holding = inside;
  m->held_for = ref;
  return inside;
}

static int advance(pam_mpc_mem* m, const double x[4], const double w[6], const double* d,
                   double h, double xn[4]) {
  m->arg[0] = x; m->arg[1] = w; m->arg[2] = d; m->arg[3] = &h;
  m->res[0] = xn;
  return pam_mpc_advance(m->arg, m->res, m->iw, m->w, 0);
}

/* Whether holding both valves from x keeps the predicted angle within the hold band of
 * ref over the horizon (Controller.hold_predicted): PAM_MPC_HOLD_BAND_DEG, or the exit
 * band while already holding for the same target. */
static int hold_predicted(pam_mpc_mem* m, const double x[4], double ref) {
  double band = PAM_MPC_HOLD_BAND_DEG, xs[4], xn[4];
  int inside = PAM_MPC_HOLD_BAND_DEG > 0, k;
  if (m->holding && m->held_for == ref && PAM_MPC_DEADBAND_EXIT_DEG > band)
    band = PAM_MPC_DEADBAND_EXIT_DEG;
  memcpy(xs, x, sizeof xs);
  for (k = 0; inside && k <= N; ++k) {
    double th = xs[0] * (180.0 / PI);
    if (!isfinite(th) || !(fabs(th - ref) < band)) inside = 0;
    if (inside && k < N) {
      if (advance(m, xs, HOLD, m->d, PAM_MPC_DT, xn)) inside = 0;
      memcpy(xs, xn, sizeof xs);
    }
  }
  m->holding = inside;
  m->held_for = ref;
  return inside;
}

int pam_mpc_segments(const pam_mpc_mem* m, double t0, double t1, double w[][6], double* h) {
  double cur[2] = {0.0, 0.0}, te = t1 - t0, start = 0.0;
  int n = 0;
  long j = m->n_sent - PAM_MPC_LINE;
  if (te <= 1e-12) return 0;
  for (j = j < 0 ? 0 : j; j < m->n_sent; ++j) {
    double ta = j * PAM_MPC_DT + m->delay_s;
    const signed char* c = m->line + 2 * (j % PAM_MPC_LINE);
    if (ta <= t0 + 1e-12) {
      cur[0] = c[0];
      cur[1] = c[1];
    } else if (ta < t1 - 1e-12) {
      if (ta - t0 - start > 1e-12 && n < PAM_MPC_MAXSEG) {
        weights_of(cur, w[n]);
        h[n++] = ta - t0 - start;
      }
      start = ta - t0;
      cur[0] = c[0];
      cur[1] = c[1];
    }
  }
  if (te - start > 1e-12 && n < PAM_MPC_MAXSEG) {
    weights_of(cur, w[n]);
    h[n++] = te - start;
  }
  return n;
}

/* The state when this sample's command starts acting (Controller.predict_arrival): x
 * propagated over the valve delay through the commands in flight; x if not finite. */
static void predict_arrival(pam_mpc_mem* m, const double x[4], double xa[4]) {
  double seg_w[PAM_MPC_MAXSEG][6], seg_h[PAM_MPC_MAXSEG], xn[4], t_k = m->n_sent * PAM_MPC_DT;
  int ns, s, i, ok = 1;
  memcpy(xa, x, sizeof(double) * 4);
  if (!(m->delay_s > 0)) return;
  ns = pam_mpc_segments(m, t_k, t_k + m->delay_s, seg_w, seg_h);
  for (s = 0; s < ns && ok; ++s) {
    ok = !advance(m, xa, seg_w[s], m->d, seg_h[s], xn);
    memcpy(xa, xn, sizeof xn);
  }
  for (i = 0; i < 4; ++i) ok = ok && isfinite(xa[i]);
  if (!ok) memcpy(xa, x, sizeof(double) * 4);
}

static void shift_warm(pam_mpc_mem* m) {
  memmove(m->u_warm, m->u_sol + 4, sizeof(double) * 4 * (N - 1));
  memcpy(m->u_warm + 4 * (N - 1), m->u_sol + 4 * (N - 1), sizeof(double) * 4);
  m->has_warm = 1;
}

/* fill and exhaust of a valve at once: the common part moved to hold (cancel_opposed) */
static void cancel_opposed(double w[6]) {
  int v;
  for (v = 0; v < 6; v += 3) {
    double c = w[v] < w[v + 2] ? w[v] : w[v + 2];
    w[v] -= c;
    w[v + 2] -= c;
    w[v + 1] += 2 * c;
  }
}

/* record the command sent at this sample (the valve line of the delay) */
static void send(pam_mpc_mem* m, const double u[2]) {
  m->codes[0] = u[0];
  m->codes[1] = u[1];
  weights_of(m->codes, m->w_prev);
  m->line[2 * (m->n_sent % PAM_MPC_LINE)] = (signed char)u[0];
  m->line[2 * (m->n_sent % PAM_MPC_LINE) + 1] = (signed char)u[1];
  m->n_sent++;
  m->n_steps++;
}

void pam_mpc_sent(pam_mpc_mem* m, const double u[2]) { send(m, u); }

void pam_mpc_filter_state(const pam_mpc_mem* m, double z[7], double p[49]) {
  memcpy(z, m->ekf_z, sizeof m->ekf_z);
  memcpy(p, m->ekf_p, sizeof m->ekf_p);
}

void pam_mpc_set_disturbance(pam_mpc_mem* m, const double* d) {
  memcpy(m->d, d ? d : D_NOM, sizeof m->d);
}

int pam_mpc_control_d(pam_mpc_mem* m, const double x_est[4], const double* d,
                      double reference_deg, double u[2]) {
  static const double CODES[3] = {1.0, 0.0, -1.0};
  int rc, status = PAM_MPC_OK, v, predictive = PAM_MPC_PREDICTIVE_HOLD && d != 0;
  double w[6], x[4];
  u[0] = u[1] = 0.0;
  pam_mpc_set_disturbance(m, d);
  predict_arrival(m, x_est, x);
  if (predictive && hold_predicted(m, x, reference_deg)) {
    m->has_warm = 0;   /* the plan is to hold: no QP needed */
    memset(m->sur, 0, sizeof m->sur);
    m->n_deadband_holds++;
    send(m, u);
    return PAM_MPC_DEADBAND;
  }
  rc = pam_mpc_rti(m, x, reference_deg, m->w_prev, m->has_warm ? m->u_warm : 0, m->u_sol);
  if (rc && m->has_warm) {
    rc = pam_mpc_rti(m, x, reference_deg, m->w_prev, 0, m->u_sol);
    if (!rc) {
      m->n_cold_retries++;
      status = PAM_MPC_RETRIED;
    }
  }
  if (rc) {
    m->n_fallbacks++;
    m->has_warm = 0;
    memset(m->sur, 0, sizeof m->sur);
    status = PAM_MPC_FALLBACK;
  } else if (!predictive && in_deadband(m, x, reference_deg)) {
    shift_warm(m);
    memset(m->sur, 0, sizeof m->sur);
    m->n_deadband_holds++;
    status = PAM_MPC_DEADBAND;
  } else {
    first_weights(m->u_sol, w);
    if (predictive && PAM_MPC_CANCEL_OPPOSED) cancel_opposed(w);
    for (v = 0; v < 2; ++v) {  /* sum-up rounding: acc += a dt, m = argmax, acc_m -= dt */
      double* acc = m->sur + 3 * v;
      int i, best = 0;
      for (i = 0; i < 3; ++i) acc[i] += w[3 * v + i] * PAM_MPC_DT;
      for (i = 1; i < 3; ++i) if (acc[i] > acc[best]) best = i;
      acc[best] -= PAM_MPC_DT;
      u[v] = CODES[best];
    }
    shift_warm(m);
  }
  send(m, u);
  return status;
}

int pam_mpc_control(pam_mpc_mem* m, const double x[4], double reference_deg, double u[2]) {
  return pam_mpc_control_d(m, x, 0, reference_deg, u);
}

int pam_mpc_step(pam_mpc_mem* m, const double y[3], double reference_deg, double u[2]) {
  if (!isfinite(y[0]) || !isfinite(y[1]) || !isfinite(y[2]) || !isfinite(reference_deg)) {
    u[0] = u[1] = 0.0;
#if PAM_MPC_EKF
    if (m->has_est) pam_mpc_ekf_update(m, 0);   /* the prior: no readings to correct it */
#endif
    send(m, u);
    m->n_fallbacks++;
    return PAM_MPC_BAD_INPUT;
  }
#if PAM_MPC_EKF
  pam_mpc_ekf_update(m, y);
  memcpy(m->x_est, m->ekf_z, sizeof m->x_est);
  return pam_mpc_control_d(m, m->x_est, m->ekf_z + 4, reference_deg, u);
#else
  {
    double x_first[4], x_hat[4];
    m->arg[0] = y;
    m->arg[1] = m->x_est;
    m->arg[2] = m->codes;
    m->res[0] = x_first;
    m->res[1] = x_hat;
    if (pam_mpc_estimate(m->arg, m->res, m->iw, m->w, 0)) return PAM_MPC_BAD_INPUT;
    memcpy(m->x_est, m->has_est ? x_hat : x_first, sizeof m->x_est);
    m->has_est = 1;
    return pam_mpc_control_d(m, m->x_est, 0, reference_deg, u);
  }
#endif
}
