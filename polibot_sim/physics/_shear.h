/* The shear law's context and small vector helpers, shared by _shear.c (the shear law) and _soil.c (the soil's
 * per-period update): polibot_sim.physics.shear_c builds both into one library. */
#ifndef POLIBOT_SHEAR_H
#define POLIBOT_SHEAR_H
#include <math.h>
#include <string.h>
#include <mujoco/mujoco.h>

typedef struct {
  int n, nside, hull, nk;
  const int *gid, *geomk, *side, *vbody, *root, *up_fwd, *up_rev;
  const double *u, *radius, *ds_fwd, *ds_rev;
  const int *kgeom, *kstart, *kcount;
  const double *ksign;
  const int *geom_to_k;
  double K, tau_d, j_max, mu_s, mu_d, v_s, v_d, mu_lat, tau_r, N_r;
  double *j, *jnew, *N, *nrm, *force, *traction, *xfrc_base;
  const double* cohesion; /* soil (polibot_sim.physics.soil): per point c A, strength c A + N tan(phi); NULL: N mu */
  double tan_phi;
  double* N_acc; /* soil: each point's load summed over the physics steps (the soil takes their mean); NULL: none */
  const double *margin0, *margin1; /* soil: each belt geom's margin at the period's start and end, ramped over its
                                      steps (the soil's surface moves smoothly); NULL: margins untouched */
  const double *tanphi_p, *K_p, *tau_r_p, *tau_d_p; /* soil zones: each point's tan(phi), K, tau_r, tau_d; NULL:
                                                       the scalars */
  const int* firm_p;            /* soil zones: 1 where a point stands on firm ground (strength N mu); NULL: none */
  const double* rut_p; /* soil: each point's share lying in its rut, 0 .. 1 (the belt between the road wheels): it
                          takes up the belt's slip on the soil and keeps its shear as a loaded point does; NULL: 0 */
} ShearCtx;

static inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline void cross3(double* out, const double* a, const double* b) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

#endif
