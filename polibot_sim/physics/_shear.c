/* The shear law of polibot_sim/physics/track.py (ShearTrack.update), in C: the same steps in the same order.
 * Built on first use against the headers of the installed mujoco wheel (polibot_sim.physics.shear_c); the
 * numpy implementation stays the reference (a test checks that both give the same run). */
#include "_shear.h"

/* each contact's normal force summed per belt geom (resultant, first moment along the geom, normal), then
 * spread over the geom's points linearly (clipped at zero, renormalised): ShearTrack.loads / _spread */
static void loads(const mjModel* m, const mjData* d, ShearCtx* c) {
  int nk = c->nk;
  double F[nk], M[nk], G[3 * nk];
  memset(F, 0, sizeof(F));
  memset(M, 0, sizeof(M));
  memset(G, 0, sizeof(G));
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
    double sc = (z * c->ksign[k] + h) / (2 * h);
    sc = sc < 0 ? 0 : sc > 1 ? 1 : sc;
    if (fn < 0) fn = 0;
    F[k] += fn;
    M[k] += fn * sc;
    for (int q = 0; q < 3; q++) G[3 * k + q] += con->frame[q] * sgn * fn;
  }
  for (int k = 0; k < nk; k++) {
    int n = c->kcount[k], a = c->kstart[k];
    double nn = sqrt(dot3(G + 3 * k, G + 3 * k));
    double sbar = F[k] > 0 ? M[k] / F[k] : 0.5;
    double s2 = n * (n + 1.0) / (12.0 * (n - 1.0)), wsum = 0;
    for (int i = 0; i < n; i++) {
      double si = (double)i / (n - 1);
      double w = 1.0 / n + (sbar - 0.5) * (si - 0.5) / s2;
      c->N[a + i] = w > 0 ? w : 0;
      wsum += c->N[a + i];
    }
    for (int i = 0; i < n; i++) {
      c->N[a + i] = F[k] * c->N[a + i] / wsum;
      for (int q = 0; q < 3; q++) c->nrm[3 * (a + i) + q] = nn > 0 ? G[3 * k + q] / nn : 0.0;
    }
  }
}

void shear_update(const mjModel* m, mjData* d, ShearCtx* c, double dt, const double* vb) {
  loads(m, d, c);
  if (c->N_acc) for (int i = 0; i < c->n; i++) c->N_acc[i] += c->N[i];
  double fsum[3] = {0, 0, 0}, tsum[3] = {0, 0, 0};
  for (int s = 0; s < c->nside; s++) c->traction[s] = 0;
  const double* hc = d->xipos + 3 * c->hull;
  /* the last expm1 and exp and their arguments: along a belt geom's points the same argument recurs (one sample
   * spacing, the unloaded points' one decay), and a result reused is the same bits as one computed again */
  double adv_last = -1.0, phi_last = 0.0, arg_last = 1.0, dec_last = 0.0;
  for (int i = 0; i < c->n; i++) {
    double K = c->K_p ? c->K_p[i] : c->K, lim = c->j_max * K;
    int g = c->gid[i], k = c->geomk[i], sd = c->side[i];
    double N = c->N[i];
    double v_b = vb[sd];
    int up = v_b >= 0 ? c->up_fwd[i] : c->up_rev[i];
    const double* j = c->j + 3 * i;
    double* jn = c->jnew + 3 * i;
    double rut = c->rut_p ? c->rut_p[i] : 0.0;
    if (!(N > 0) && !(rut > 0) && j[0] == 0 && j[1] == 0 && j[2] == 0 &&
        (up < 0 || (c->j[3 * up] == 0 && c->j[3 * up + 1] == 0 && c->j[3 * up + 2] == 0))) {
      jn[0] = jn[1] = jn[2] = 0;  /* in the air with no shear to carry: stays exactly zero (as the full update) */
      c->force[3 * i] = c->force[3 * i + 1] = c->force[3 * i + 2] = 0;
      continue;
    }
    const double* xm = d->geom_xmat + 9 * g;
    const double* nv = c->nrm + 3 * i;
    double axis[3] = {xm[2], xm[5], xm[8]}, P[3], vel[3], r[3], wr[3], t[3];
    for (int q = 0; q < 3; q++) P[q] = d->geom_xpos[3 * g + q] + axis[q] * c->u[i] - nv[q] * c->radius[i];
    const double* cv = d->cvel + 6 * c->vbody[i];
    const double* com = d->subtree_com + 3 * c->root[i];
    for (int q = 0; q < 3; q++) r[q] = P[q] - com[q];
    cross3(wr, cv, r);
    for (int q = 0; q < 3; q++) {
      t[q] = axis[q] * c->ksign[k];
      vel[q] = cv[3 + q] + wr[q] + t[q] * v_b;
    }
    double vn = dot3(vel, nv);
    for (int q = 0; q < 3; q++) vel[q] -= vn * nv[q];
    double ds = v_b >= 0 ? c->ds_fwd[i] : c->ds_rev[i];
    double jdot[3], x[3], F[3];
    /* dj/dt = v - a (j - j_up), integrated exactly over the step for frozen v and j_up */
    double adv = fabs(v_b) / ds;
    double phi = phi_last;
    if (!(adv == adv_last)) {
      phi = adv * dt > 1e-9 ? -expm1(-adv * dt) / adv : dt;
      adv_last = adv;
      phi_last = phi;
    }
    double sN = N / c->N_r;
    sN = sN < 0 ? 0 : sN > 1 ? 1 : sN;
    if (rut > sN) sN = rut;
    for (int q = 0; q < 3; q++) {
      double ju = up >= 0 ? c->j[3 * up + q] : 0.0;
      jn[q] = j[q] + phi * (vel[q] * sN - adv * (j[q] - ju));
      jdot[q] = (jn[q] - j[q]) / dt;
    }
    double jnn = dot3(jn, nv);
    for (int q = 0; q < 3; q++) jn[q] -= jnn * nv[q];
    double mag = sqrt(dot3(jn, jn));
    if (mag > lim) for (int q = 0; q < 3; q++) jn[q] *= lim / mag;
    double rel_n = c->rut_p ? 1.0 - sN : 1.0 - N / c->N_r;
    if (rel_n > 0) {
      double arg = -dt / (c->tau_r_p ? c->tau_r_p[i] : c->tau_r) * rel_n, dec = dec_last;
      if (!(arg == arg_last)) {
        dec = exp(arg);
        arg_last = arg;
        dec_last = dec;
      }
      for (int q = 0; q < 3; q++) jn[q] *= dec;
    }
    if (!(N > 0)) {
      c->force[3 * i] = c->force[3 * i + 1] = c->force[3 * i + 2] = 0;
      continue;
    }
    double tau_d = c->tau_d_p ? c->tau_d_p[i] : c->tau_d;
    for (int q = 0; q < 3; q++) x[q] = jn[q] + tau_d * jdot[q];
    double xn = dot3(x, nv);
    for (int q = 0; q < 3; q++) x[q] -= xn * nv[q];
    double xmag = sqrt(dot3(x, x)), sp = sqrt(dot3(vel, vel));
    double uu = (sp - c->v_s) / (c->v_d - c->v_s);
    uu = uu < 0 ? 0 : uu > 1 ? 1 : uu;
    double mu = c->mu_s + (c->mu_d - c->mu_s) * uu * uu * (3.0 - 2.0 * uu);
    double gain = xmag < 1e-12 * K ? 1.0 / K : -expm1(-xmag / K) / xmag;
    if (c->cohesion && !(c->firm_p && c->firm_p[i])) {
      /* the cohesion is taken up with the load over N_r, as the shear is: continuous in N at contact */
      double sc = N < c->N_r ? N / c->N_r : 1.0;
      double strength = c->cohesion[i] * sc + N * (c->tanphi_p ? c->tanphi_p[i] : c->tan_phi);
      for (int q = 0; q < 3; q++) F[q] = -(strength * gain) * x[q];
    } else {
      for (int q = 0; q < 3; q++) F[q] = -(N * mu * gain) * x[q];
    }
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
    if (c->margin0) {
      double f = (i + 1.0) / nsub;
      for (int k = 0; k < c->nk; k++) m->geom_margin[c->kgeom[k]] = c->margin0[k] + (c->margin1[k] - c->margin0[k]) * f;
    }
    for (int s = 0; s < 2; s++) vb[s] = d->qvel[dof[s]] * scale[s] * r;
    shear_update(m, d, c, m->opt.timestep, vb);
    if (voltage) for (int s = 0; s < 2; s++) d->qfrc_applied[dof[s]] = -c->traction[s] * r;
    if (i < nsub - 1) m->opt.disableflags = flags | mjDSBL_SENSOR;
    mj_step(m, d);
    m->opt.disableflags = flags;
  }
}
