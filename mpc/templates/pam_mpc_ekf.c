/* pam_mpc_ekf.c: the extended Kalman filter of the controller (see pam_mpc.h).
 * Mirrors mpc/estimator.py, ExtendedKalmanFilter.predict and .correct, operation for
 * operation over 7 x 7 column-major arrays; the model's segment and its Jacobian come from
 * pam_mpc_ekf_seg (pam_mpc_gen.c). No dynamic memory. */
#include <math.h>
#include <string.h>
#include "pam_mpc.h"

#define NZ 7
static const double ZS[NZ] = PAM_MPC_EKF_ZSCALE;
static const double QD[NZ] = PAM_MPC_EKF_Q;
static const double RD[3] = PAM_MPC_EKF_R;
static const double P0[NZ] = PAM_MPC_EKF_P0;
static const double H[3 * NZ] = PAM_MPC_EKF_H;
static const double Y0[3] = PAM_MPC_EKF_Y0;
static const double D_NOM[PAM_MPC_ND] = PAM_MPC_D_INIT;

static void ekf_initial(pam_mpc_mem* m, const double y[3], int keep_d) {
  double x[4];
  int i;
  m->arg[0] = y;
  m->res[0] = x;
  pam_mpc_meas(m->arg, m->res, m->iw, m->w, 0);
  memcpy(m->ekf_z, x, sizeof x);
  if (!keep_d) memcpy(m->ekf_z + 4, D_NOM, sizeof D_NOM);
  memset(m->ekf_p, 0, sizeof m->ekf_p);
  for (i = 0; i < NZ; ++i) m->ekf_p[i * (NZ + 1)] = P0[i];
}

/* c = a b' (transb) or a b, n x n column-major */
static void mul(const double* a, const double* b, double* c, int transb) {
  int i, j, l;
  for (j = 0; j < NZ; ++j)
    for (i = 0; i < NZ; ++i) {
      double v = 0;
      for (l = 0; l < NZ; ++l) v += a[i + NZ * l] * (transb ? b[j + NZ * l] : b[l + NZ * j]);
      c[i + NZ * j] = v;
    }
}

/* prior of this sample: z over the valve segments of [t0, t0 + dt], P = A_s P A_s' + Q.
 * 0 on success (finite). */
static int ekf_predict(pam_mpc_mem* m) {
  double seg_w[PAM_MPC_MAXSEG][6], seg_h[PAM_MPC_MAXSEG], zn[NZ], a[NZ * NZ], as[NZ * NZ];
  double t0 = (m->n_sent - 1) * PAM_MPC_DT;
  double* tmp = m->ekf_tmp;
  int ns = pam_mpc_segments(m, t0, t0 + PAM_MPC_DT, seg_w, seg_h), s, i, j;
  memcpy(m->ekf_zp, m->ekf_z, sizeof m->ekf_zp);
  memset(as, 0, sizeof as);
  for (i = 0; i < NZ; ++i) as[i * (NZ + 1)] = 1.0;
  for (s = 0; s < ns; ++s) {  /* A = A_step A over the substeps of each segment */
    double h = seg_h[s] / PAM_MPC_EKF_SUBSTEPS;
    int q;
    for (q = 0; q < PAM_MPC_EKF_SUBSTEPS; ++q) {
      m->arg[0] = m->ekf_zp; m->arg[1] = seg_w[s]; m->arg[2] = &h;
      m->res[0] = zn; m->res[1] = a;
      if (pam_mpc_ekf_seg(m->arg, m->res, m->iw, m->w, 0)) return 1;
      memcpy(m->ekf_zp, zn, sizeof zn);
      mul(a, as, tmp, 0);
      memcpy(as, tmp, sizeof as);
    }
  }
  for (i = 0; i < NZ; ++i) if (!isfinite(m->ekf_zp[i])) return 1;
  for (j = 0; j < NZ; ++j)
    for (i = 0; i < NZ; ++i) as[i + NZ * j] = as[i + NZ * j] * ZS[j] / ZS[i];
  mul(as, m->ekf_p, tmp, 0);
  mul(tmp, as, m->ekf_pp, 1);
  for (i = 0; i < NZ; ++i) m->ekf_pp[i * (NZ + 1)] += QD[i];
  for (i = 0; i < NZ * NZ; ++i) if (!isfinite(m->ekf_pp[i])) return 1;
  return 0;
}

/* posterior from the prior and readings y: Joseph form, flow scales clipped */
static void ekf_correct(pam_mpc_mem* m, const double y[3]) {
  double hs[3 * NZ], hp[3 * NZ], s[9], e[3], k[NZ * 3], ikh[NZ * NZ];
  double* tmp = m->ekf_tmp;
  int i, j, l;
  for (j = 0; j < NZ; ++j)
    for (i = 0; i < 3; ++i) hs[i + 3 * j] = H[i + 3 * j] * ZS[j];
  for (i = 0; i < 3; ++i) {
    double v = y[i] - Y0[i];
    for (j = 0; j < NZ; ++j) v -= H[i + 3 * j] * m->ekf_zp[j];
    e[i] = v;
  }
  for (j = 0; j < NZ; ++j)   /* hp = hs P */
    for (i = 0; i < 3; ++i) {
      double v = 0;
      for (l = 0; l < NZ; ++l) v += hs[i + 3 * l] * m->ekf_pp[l + NZ * j];
      hp[i + 3 * j] = v;
    }
  for (j = 0; j < 3; ++j)    /* S = hp hs' + R */
    for (i = 0; i < 3; ++i) {
      double v = i == j ? RD[i] : 0.0;
      for (l = 0; l < NZ; ++l) v += hp[i + 3 * l] * hs[j + 3 * l];
      s[i + 3 * j] = v;
    }
  {  /* K' = S^-1 hp (Cholesky of the 3 x 3 S) */
    double c[9] = {0};
    c[0] = sqrt(s[0]);
    c[1] = s[1] / c[0];
    c[2] = s[2] / c[0];
    c[4] = sqrt(s[4] - c[1] * c[1]);
    c[5] = (s[5] - c[2] * c[1]) / c[4];
    c[8] = sqrt(s[8] - c[2] * c[2] - c[5] * c[5]);
    for (j = 0; j < NZ; ++j) {
      double b0 = hp[3 * j], b1 = hp[1 + 3 * j], b2 = hp[2 + 3 * j];
      b0 /= c[0];
      b1 = (b1 - c[1] * b0) / c[4];
      b2 = (b2 - c[2] * b0 - c[5] * b1) / c[8];
      b2 /= c[8];
      b1 = (b1 - c[5] * b2) / c[4];
      b0 = (b0 - c[1] * b1 - c[2] * b2) / c[0];
      k[j] = b0; k[j + NZ] = b1; k[j + 2 * NZ] = b2;
    }
  }
  for (j = 0; j < NZ; ++j)   /* ikh = I - K hs */
    for (i = 0; i < NZ; ++i) {
      double v = i == j ? 1.0 : 0.0;
      for (l = 0; l < 3; ++l) v -= k[i + NZ * l] * hs[l + 3 * j];
      ikh[i + NZ * j] = v;
    }
  mul(ikh, m->ekf_pp, tmp, 0);
  mul(tmp, ikh, m->ekf_p, 1);
  for (j = 0; j < NZ; ++j)   /* + K R K' */
    for (i = 0; i < NZ; ++i) {
      double v = 0;
      for (l = 0; l < 3; ++l) v += k[i + NZ * l] * RD[l] * k[j + NZ * l];
      m->ekf_p[i + NZ * j] += v;
    }
  for (i = 0; i < NZ; ++i) {
    double v = 0;
    for (l = 0; l < 3; ++l) v += k[i + NZ * l] * e[l];
    m->ekf_z[i] = m->ekf_zp[i] + ZS[i] * v;
  }
  for (i = 5; i < NZ; ++i) {
    if (m->ekf_z[i] < PAM_MPC_EKF_FLOW_LO) m->ekf_z[i] = PAM_MPC_EKF_FLOW_LO;
    if (m->ekf_z[i] > PAM_MPC_EKF_FLOW_HI) m->ekf_z[i] = PAM_MPC_EKF_FLOW_HI;
  }
  for (j = 0; j < NZ; ++j)
    for (i = 0; i < j; ++i) {
      double v = 0.5 * (m->ekf_p[i + NZ * j] + m->ekf_p[j + NZ * i]);
      m->ekf_p[i + NZ * j] = m->ekf_p[j + NZ * i] = v;
    }
}

int pam_mpc_ekf_update(pam_mpc_mem* m, const double* y) {
  if (!m->has_est) {
    ekf_initial(m, y, 0);
    m->has_est = 1;
    return 0;
  }
  if (ekf_predict(m)) {   /* the prediction failed: restart from the readings, keep d */
    if (y) ekf_initial(m, y, 1);
    return 1;
  }
  if (!y) {               /* no usable readings: the prior */
    memcpy(m->ekf_z, m->ekf_zp, sizeof m->ekf_z);
    memcpy(m->ekf_p, m->ekf_pp, sizeof m->ekf_p);
    return 0;
  }
  ekf_correct(m, y);
  return 0;
}
