/* The shear law of polibot_sim/physics/track.py (ShearTrack.update), in C: the same steps in the same order.
 * Built on first use against the headers of the installed mujoco wheel (polibot_sim.physics.shear_c); the
 * numpy implementation stays the reference (a test checks that both give the same run). */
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
  double K, tau_d, j_max, mu_s, mu_d, v_s, v_d, mu_lat;
  double *j, *jnew, *N, *nrm, *force, *traction, *xfrc_base;
} ShearCtx;

static double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void cross3(double* out, const double* a, const double* b) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

static void loads(const mjModel* m, const mjData* d, ShearCtx* c) {
  memset(c->N, 0, sizeof(double) * c->n);
  memset(c->nrm, 0, sizeof(double) * 3 * c->n);
  for (int i = 0; i < d->ncon; i++) {
    const mjContact* con = d->contact + i;
    int k1 = c->geom_to_k[con->geom[0]], k2 = c->geom_to_k[con->geom[1]];
    if ((k1 < 0 && k2 < 0) || con->efc_address < 0) continue;
    int k = k2 >= 0 ? k2 : k1;
    double sgn = k2 >= 0 ? 1.0 : -1.0;
    double fn = d->efc_force[con->efc_address];
    int g = c->kgeom[k];
    const double* xm = d->geom_xmat + 9 * g;
    double axis[3] = {xm[2], xm[5], xm[8]};
    double rel[3] = {con->pos[0] - d->geom_xpos[3 * g], con->pos[1] - d->geom_xpos[3 * g + 1],
                     con->pos[2] - d->geom_xpos[3 * g + 2]};
    double z = dot3(rel, axis), h = m->geom_size[3 * g + 1];
    int cnt = c->kcount[k];
    double f = (z * c->ksign[k] + h) / (2 * h);
    f = (f < 0 ? 0 : f > 1 ? 1 : f) * (cnt - 1);
    int i0 = (int)floor(f);
    if (i0 > cnt - 2) i0 = cnt - 2;
    double w = f - i0;
    int a = c->kstart[k] + i0;
    if (fn < 0) fn = 0;
    double w0 = fn * (1 - w), w1 = fn * w;
    c->N[a] += w0;
    c->N[a + 1] += w1;
    for (int q = 0; q < 3; q++) {
      double nq = con->frame[q] * sgn;
      c->nrm[3 * a + q] += nq * w0;
      c->nrm[3 * (a + 1) + q] += nq * w1;
    }
  }
  for (int i = 0; i < c->n; i++) {
    double* nv = c->nrm + 3 * i;
    double nn = sqrt(dot3(nv, nv));
    if (nn > 0) { nv[0] /= nn; nv[1] /= nn; nv[2] /= nn; }
  }
}

void shear_update(const mjModel* m, mjData* d, ShearCtx* c, double dt, const double* vb) {
  loads(m, d, c);
  double fsum[3] = {0, 0, 0}, tsum[3] = {0, 0, 0};
  for (int s = 0; s < c->nside; s++) c->traction[s] = 0;
  const double* hc = d->xipos + 3 * c->hull;
  double K = c->K, lim = c->j_max * c->K;
  for (int i = 0; i < c->n; i++) {
    int g = c->gid[i], k = c->geomk[i], sd = c->side[i];
    const double* xm = d->geom_xmat + 9 * g;
    const double* nv = c->nrm + 3 * i;
    double axis[3] = {xm[2], xm[5], xm[8]}, P[3], vel[3], r[3], wr[3], t[3];
    double N = c->N[i];
    for (int q = 0; q < 3; q++) P[q] = d->geom_xpos[3 * g + q] + axis[q] * c->u[i] - nv[q] * c->radius[i];
    const double* cv = d->cvel + 6 * c->vbody[i];
    const double* com = d->subtree_com + 3 * c->root[i];
    for (int q = 0; q < 3; q++) r[q] = P[q] - com[q];
    cross3(wr, cv, r);
    double v_b = vb[sd];
    for (int q = 0; q < 3; q++) {
      t[q] = axis[q] * c->ksign[k];
      vel[q] = cv[3 + q] + wr[q] + t[q] * v_b;
    }
    double vn = dot3(vel, nv);
    for (int q = 0; q < 3; q++) vel[q] -= vn * nv[q];
    int up = v_b >= 0 ? c->up_fwd[i] : c->up_rev[i];
    double ds = v_b >= 0 ? c->ds_fwd[i] : c->ds_rev[i];
    const double* j = c->j + 3 * i;
    double* jn = c->jnew + 3 * i;
    double jdot[3], x[3], F[3];
    double adv = fabs(v_b) / ds;
    for (int q = 0; q < 3; q++) {
      double ju = up >= 0 ? c->j[3 * up + q] : 0.0;
      jdot[q] = vel[q] - adv * (j[q] - ju);
      jn[q] = j[q] + dt * jdot[q];
    }
    double jnn = dot3(jn, nv);
    for (int q = 0; q < 3; q++) jn[q] -= jnn * nv[q];
    double mag = sqrt(dot3(jn, jn));
    if (mag > lim) for (int q = 0; q < 3; q++) jn[q] *= lim / mag;
    if (!(N > 0)) {
      jn[0] = jn[1] = jn[2] = 0;
      c->force[3 * i] = c->force[3 * i + 1] = c->force[3 * i + 2] = 0;
      continue;
    }
    for (int q = 0; q < 3; q++) x[q] = jn[q] + c->tau_d * jdot[q];
    double xmag = sqrt(dot3(x, x)), sp = sqrt(dot3(vel, vel));
    double uu = (sp - c->v_s) / (c->v_d - c->v_s);
    uu = uu < 0 ? 0 : uu > 1 ? 1 : uu;
    double mu = c->mu_s + (c->mu_d - c->mu_s) * uu * uu * (3.0 - 2.0 * uu);
    double gain = xmag < 1e-12 * K ? 1.0 / K : -expm1(-xmag / K) / xmag;
    for (int q = 0; q < 3; q++) F[q] = -(N * mu * gain) * x[q];
    if (c->mu_lat != 1.0) {
      double lat[3];
      cross3(lat, nv, t);
      double ln = sqrt(dot3(lat, lat));
      if (ln > 0) {
        double fl = dot3(F, lat) / (ln * ln);
        for (int q = 0; q < 3; q++) F[q] += (c->mu_lat - 1.0) * fl * lat[q];
      }
    }
    for (int q = 0; q < 3; q++) c->force[3 * i + q] = F[q];
    c->traction[sd] -= dot3(F, t);
    double rb[3], tq[3];
    for (int q = 0; q < 3; q++) rb[q] = P[q] - hc[q];
    cross3(tq, rb, F);
    for (int q = 0; q < 3; q++) { fsum[q] += F[q]; tsum[q] += tq[q]; }
  }
  memcpy(c->j, c->jnew, sizeof(double) * 3 * c->n);
  double* xf = d->xfrc_applied + 6 * c->hull;
  for (int q = 0; q < 3; q++) {
    xf[q] = c->xfrc_base[q] + fsum[q];
    xf[3 + q] = c->xfrc_base[3 + q] + tsum[q];
  }
}

/* One control period: before every physics step, the belt speeds from the sprockets, the shear forces, and in
 * torque mode the traction's load on the sprockets; sensors are computed at the last step only. */
void shear_period(mjModel* m, mjData* d, ShearCtx* c, int nsub, int voltage, const double* scale, double r,
                  const int* dof) {
  int flags = m->opt.disableflags;
  double vb[2];
  for (int i = 0; i < nsub; i++) {
    for (int s = 0; s < 2; s++) vb[s] = d->qvel[dof[s]] * scale[s] * r;
    shear_update(m, d, c, m->opt.timestep, vb);
    if (voltage) for (int s = 0; s < 2; s++) d->qfrc_applied[dof[s]] = -c->traction[s] * r;
    if (i < nsub - 1) m->opt.disableflags = flags | mjDSBL_SENSOR;
    mj_step(m, d);
    m->opt.disableflags = flags;
  }
}
