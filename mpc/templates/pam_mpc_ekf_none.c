/* pam_mpc_ekf.c: exported with the speed-only estimate (no filter). */
#include "pam_mpc.h"
int pam_mpc_ekf_update(pam_mpc_mem* mem, const double* y) { (void)mem; (void)y; return 1; }
