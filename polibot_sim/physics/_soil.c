/* The soil's once-a-period update of polibot_sim/physics/soil.py (SoilLaw._soil_update with _footprints,
 * _relaxation, _depth and _rut_share), in C: the same steps in the same order.  The numpy implementation stays the
 * reference (test/physics/test_soil.py checks that both give the same run); the rut grid's tiles stay in Python
 * (RutGrid), which makes sure that the dense window handed in here covers every cell the update reads or raises. */
#include "_shear.h"

typedef struct {
  int nb;        /* sub-samples across the belt */
  int surf;      /* the soil's surface: 0 the plane z = tan(slope) x (slope 0: z = 0), 1 the profile (prof_x, prof_h) */
  int nprof;     /* the profile's samples */
  int hbed;      /* 1: the bed follows the profile's normal (a height field lowered straight down); 0: the bed is 1 D */
  double dx, N_ref, h_rut, v_r, b, D, k_c, tau, slope, g_max, mass;
  const double* inertia; /* 3 x 3, the robot's rotational inertia about its centre of mass in the hull's frame */
  const double *across, *l, *area, *area_g, *inner, *n_inner, *prof_x, *prof_h;
  const double* w_scale; /* each belt geom's load to its loaded share, 1 / (N_ref points) */
  const double *k_g, *n_g, *k0_g, *Au_g; /* each belt geom's ground (its zone): k_eq, n, k0, A_u */
  const int* firm_g;                     /* each belt geom: 1 on firm ground */
  double *p_f, *z, *z_s, *resist, *rut, *bed, *m0, *m1; /* the law's state (SoilLaw's arrays) */
} SoilCtx;

static double interp(const SoilCtx* s, double x) { /* numpy.interp on the profile */
  const double *xp = s->prof_x, *fp = s->prof_h;
  int n = s->nprof;
  if (!(x > xp[0])) return fp[0];
  if (!(x < xp[n - 1])) return fp[n - 1];
  int lo = 0, hi = n - 1;
  while (hi - lo > 1) {
    int mid = (lo + hi) / 2;
    if (xp[mid] <= x) lo = mid; else hi = mid;
  }
  return (fp[hi] - fp[lo]) / (xp[hi] - xp[lo]) * (x - xp[lo]) + fp[lo];
}

static void surface(const SoilCtx* s, double x, double* h, double* nrm) { /* SoilLaw._surface */
  if (s->surf == 0) {
    *h = tan(s->slope) * x;
    nrm[0] = -sin(s->slope), nrm[1] = 0.0, nrm[2] = cos(s->slope);
    return;
  }
  double e = 1e-3, hp = (interp(s, x + e) - interp(s, x - e)) / (2 * e), nn = sqrt(1.0 + hp * hp);
  *h = interp(s, x);
  nrm[0] = -hp / nn, nrm[1] = 0.0, nrm[2] = 1.0 / nn;
}

/* the window's 2 x 2 cells around (x, y) and the place between their centres; 0 when they are outside it */
static int stencil(const SoilCtx* s, int W, int w0x, int w0y, double x, double y, int* i, int* j, double* fx,
                   double* fy) {
  double u = x / s->dx - 0.5, v = y / s->dx - 0.5, fu = floor(u), fv = floor(v);
  *i = (int)fu - w0x, *j = (int)fv - w0y, *fx = u - fu, *fy = v - fv;
  return *i >= 0 && *j >= 0 && *i + 1 < W && *j + 1 < W;
}

static double read_cell(const double* win, int W, int i, int j, double fx, double fy) { /* RutGrid.read */
  const double* w = win + (size_t)i * W + j;
  return (1 - fx) * ((1 - fy) * w[0] + fy * w[1]) + fx * ((1 - fy) * w[W] + fy * w[W + 1]);
}

/* the roots of det(S - lambda M) for the symmetric 3 x 3 pencil (soil.py's _pencil_eigvals) */
static void pencil_eigvals(const double S[3][3], const double M[3][3], double* lam) {
  double a = S[0][0], b = S[0][1], c = S[0][2], e = S[1][1], f = S[1][2], i = S[2][2];
  double A = M[0][0], B = M[0][1], Cc = M[0][2], E = M[1][1], F = M[1][2], II = M[2][2];
  double sa = e * i - f * f, sb = c * f - b * i, sc = b * f - c * e, se = a * i - c * c, sf = b * c - a * f,
         si = a * e - b * b;
  double ma = E * II - F * F, mb = Cc * F - B * II, mc = B * F - Cc * E, me = A * II - Cc * Cc, mf = B * Cc - A * F,
         mi = A * E - B * B;
  double det_s = a * sa + b * sb + c * sc, det_m = A * ma + B * mb + Cc * mc;
  double c1 = sa * A + se * E + si * II + 2.0 * (sb * B + sc * Cc + sf * F);
  double c2 = ma * a + me * e + mi * i + 2.0 * (mb * b + mc * c + mf * f);
  double a3 = -c2 / det_m, b3 = c1 / det_m, c3 = -det_s / det_m;
  double p = b3 - a3 * a3 / 3.0, q = 2.0 * a3 * a3 * a3 / 27.0 - a3 * b3 / 3.0 + c3;
  if (p >= 0.0) {
    lam[0] = lam[1] = lam[2] = -a3 / 3.0;
    return;
  }
  double r = sqrt(-p / 3.0), arg = 3.0 * q / (2.0 * p * r);
  double ph = acos(arg < -1.0 ? -1.0 : arg > 1.0 ? 1.0 : arg);
  for (int k = 0; k < 3; k++) lam[k] = 2.0 * r * cos((ph - 2.0 * 3.14159265358979323846 * k) / 3.0) - a3 / 3.0;
}

/* SoilLaw._relaxation: the share of its load change the soil takes up this period */
static double relaxation(const mjData* d, const ShearCtx* c, const SoilCtx* s, double T, const double* N_g,
                         const double* zu_g) {
  double alpha = -expm1(-T / s->tau), w[c->nk], Dk[c->nk], ws = 0.0, cx = 0.0, cy = 0.0;
  for (int k = 0; k < c->nk; k++) {
    double wk = N_g[k] * s->w_scale[k];
    w[k] = wk < 1.0 ? wk : 1.0;
    ws += w[k];
  }
  if (ws <= 0.0) return alpha;
  for (int k = 0; k < c->nk; k++) {
    double A = s->area_g[k], kk = s->firm_g[k] ? 1.0 : s->k_g[k], n = s->n_g[k];
    double zy = pow(N_g[k] / (A * kk), 1.0 / n);
    if (zu_g[k] > zy) zy = zu_g[k];
    if (zy < 1e-6) zy = 1e-6;
    double st = A * n * kk * pow(zy, n - 1.0);
    Dk[k] = w[k] * (s->firm_g[k] || st > s->k_c ? s->k_c : st);
    const double* x = d->geom_xpos + 3 * c->kgeom[k];
    cx += w[k] * x[0], cy += w[k] * x[1];
  }
  cx /= ws, cy /= ws;
  double S[3][3] = {{0}};
  for (int k = 0; k < c->nk; k++) {
    const double* x = d->geom_xpos + 3 * c->kgeom[k];
    double F[3] = {1.0, x[0] - cx, x[1] - cy};
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++) S[a][b] += F[a] * Dk[k] * F[b];
  }
  /* SoilLaw._rigid_inertia: heave at c and rotations about the horizontal axes through it */
  const double* H = d->xmat + 9 * c->hull;
  double HI[9], I[9];
  for (int a = 0; a < 3; a++)
    for (int b = 0; b < 3; b++) {
      HI[3 * a + b] = 0.0;
      for (int q = 0; q < 3; q++) HI[3 * a + b] += H[3 * a + q] * s->inertia[3 * q + b];
    }
  for (int a = 0; a < 3; a++)
    for (int b = 0; b < 3; b++) {
      I[3 * a + b] = 0.0;
      for (int q = 0; q < 3; q++) I[3 * a + b] += HI[3 * a + q] * H[3 * b + q];
    }
  double M = s->mass, rx = d->subtree_com[0] - cx, ry = d->subtree_com[1] - cy, ixy = M * rx * ry - I[1];
  double Mm[3][3] = {{M, M * rx, M * ry}, {M * rx, M * rx * rx + I[4], ixy}, {M * ry, ixy, M * ry * ry + I[0]}};
  double lam[3], big = -INFINITY, low = INFINITY;
  pencil_eigvals(S, Mm, lam);
  for (int k = 0; k < 3; k++) big = lam[k] > big ? lam[k] : big;
  for (int k = 0; k < 3; k++) if (lam[k] > 1e-9 * big && lam[k] < low) low = lam[k];
  double g = s->g_max * low * T * T;
  return g < alpha ? g : alpha;
}

/* the footprints (soil.py's _footprints): the belt's bottom points B, the surface under them, the sub-samples'
 * places Q and the rut there, the horizontal velocities, each side's motion and its points front first, and the
 * rut ahead of each side's front; 0 when a cell read is outside the window (nothing changed then) */
static int footprints(const mjData* d, const ShearCtx* c, const SoilCtx* s, const double* win, int W, int w0x,
                      int w0y, const double* loaded, double* B, double* h_s, double* nrm, double* Q, double* zu,
                      double* vh, double* dside, int* order, int* nside_pts, double* prior) {
  int n = c->n, nb = s->nb;
  for (int i = 0; i < n; i++) {
    int g = c->gid[i];
    const double* xm = d->geom_xmat + 9 * g;
    double axis[3] = {xm[2], xm[5], xm[8]}, A[3], lat[3], r[3], wr[3], v[3];
    for (int q = 0; q < 3; q++) A[q] = d->geom_xpos[3 * g + q] + axis[q] * c->u[i];
    double* nv = nrm + 3 * i;
    surface(s, A[0], h_s + i, nv);
    for (int q = 0; q < 3; q++) B[3 * i + q] = A[q] - nv[q] * c->radius[i];
    cross3(lat, nv, axis);
    double ln = sqrt(dot3(lat, lat));
    ln = ln > 1e-12 ? ln : 1e-12;
    for (int k = 0; k < nb; k++) {
      double* qk = Q + 3 * (i * nb + k);
      for (int q = 0; q < 3; q++) qk[q] = B[3 * i + q] + lat[q] / ln * s->across[k];
      int ci, cj;
      double fx, fy;
      if (!stencil(s, W, w0x, w0y, qk[0], qk[1], &ci, &cj, &fx, &fy)) return 0;
      zu[i * nb + k] = read_cell(win, W, ci, cj, fx, fy);
    }
    const double* cv = d->cvel + 6 * c->vbody[i];
    const double* com = d->subtree_com + 3 * c->root[i];
    for (int q = 0; q < 3; q++) r[q] = B[3 * i + q] - com[q];
    cross3(wr, cv, r);
    for (int q = 0; q < 3; q++) v[q] = cv[3 + q] + wr[q];
    double vn = dot3(v, nv);
    for (int q = 0; q < 3; q++) vh[3 * i + q] = v[q] - vn * nv[q];
  }
  for (int sd = 0; sd < 2; sd++) {
    double mv[3] = {0, 0, 0}, ws = 0.0;
    int m = 0, *ord = order + sd * n;
    for (int i = 0; i < n; i++) {
      if (c->side[i] != sd) continue;
      ord[m++] = i;
      ws += loaded[i];
      for (int q = 0; q < 3; q++) mv[q] += loaded[i] * vh[3 * i + q];
    }
    nside_pts[sd] = m;
    double* ds = dside + 3 * sd;
    if (ws > 0) for (int q = 0; q < 3; q++) mv[q] /= ws;
    else mv[0] = mv[1] = mv[2] = 0.0;
    double mn = sqrt(dot3(mv, mv));
    mn = mn > 1e-12 ? mn : 1e-12;
    for (int q = 0; q < 3; q++) ds[q] = mv[q] / mn;
    double key[n];
    for (int a = 0; a < m; a++) key[a] = dot3(B + 3 * ord[a], ds);
    for (int a = 1; a < m; a++) { /* front (along the motion) first: insertion sort, stable */
      int oi = ord[a];
      double kv = key[a];
      int b = a - 1;
      for (; b >= 0 && key[b] < kv; b--) key[b + 1] = key[b], ord[b + 1] = ord[b];
      key[b + 1] = kv, ord[b + 1] = oi;
    }
    if (m == 0) {
      for (int k = 0; k < nb; k++) prior[sd * nb + k] = 0.0;
      continue;
    }
    int f = ord[0];
    double ahead = s->l[f] / 2 + 1.5 * s->dx;
    for (int k = 0; k < nb; k++) {
      const double* qk = Q + 3 * (f * nb + k);
      int ci, cj;
      double fx, fy;
      if (!stencil(s, W, w0x, w0y, qk[0] + ds[0] * ahead, qk[1] + ds[1] * ahead, &ci, &cj, &fx, &fy)) return 0;
      prior[sd * nb + k] = read_cell(win, W, ci, cj, fx, fy);
    }
  }
  return 1;
}

/* SoilLaw._rut_share: each point's share lying in its rut */
static void rut_share(const ShearCtx* c, const SoilCtx* s, const double* B, const double* h_s, const double* zu,
                      const double* loaded, const double* dside, const int* order, const int* nside_pts) {
  int n = c->n, nb = s->nb;
  for (int i = 0; i < n; i++) {
    double zm = 0.0;
    for (int k = 0; k < nb; k++) zm += zu[i * nb + k];
    double gap = B[3 * i + 2] - (h_s[i] - zm / nb), sh = 1.0 - gap / s->h_rut;
    sh = sh < 0.0 ? 0.0 : sh > 1.0 ? 1.0 : sh;
    s->rut[i] = s->firm_g[c->geomk[i]] ? 0.0 : sh;
  }
  for (int sd = 0; sd < 2; sd++) {
    const int* ord = order + sd * n;
    int m = nside_pts[sd];
    const double* ds = dside + 3 * sd;
    for (int a = 0; a < m; a++) {
      int i = ord[a];
      double ai = dot3(B + 3 * i, ds), best = 0.0;
      for (int b = 0; b < m; b++) {
        int j = ord[b];
        double be = 0.5 + (dot3(B + 3 * j, ds) - ai) / s->dx;
        be = be < 0.0 ? 0.0 : be > 1.0 ? 1.0 : be;
        if (be * loaded[j] > best) best = be * loaded[j];
      }
      if (best < s->rut[i]) s->rut[i] = best;
    }
  }
}

/* each plate's depth this period (soil.py's _depth on the pressure the soil has taken up, _relaxation) and
 * whether it yields (along the virgin curve, loaded); kk: each plate's k_eq (1 on firm ground) */
static void plates(const mjData* d, const ShearCtx* c, SoilCtx* s, double T, const double* N, const double* zu,
                   double* kk, double* z_g, int* yielding) {
  int n = c->n, nk = c->nk, nb = s->nb;
  double zu_g[nk], N_g[nk], p_u[nk], k_u[nk], pg[nk];
  memset(zu_g, 0, sizeof(zu_g));
  memset(N_g, 0, sizeof(N_g));
  memset(pg, 0, sizeof(pg));
  for (int i = 0; i < n; i++) { /* the soil under a plate: the mean over its inner points' cells */
    double zs = 0.0;
    for (int k = 0; k < nb; k++) zs += zu[i * nb + k];
    zu_g[c->geomk[i]] += zs * s->inner[i];
    N_g[c->geomk[i]] += N[i];
  }
  for (int k = 0; k < nk; k++) {
    zu_g[k] /= s->n_inner[k] * nb;
    kk[k] = s->firm_g[k] ? 1.0 : s->k_g[k];
    p_u[k] = kk[k] * pow(zu_g[k], s->n_g[k]);
    k_u[k] = s->k0_g[k] + s->Au_g[k] * zu_g[k];
  }
  double rel = relaxation(d, c, s, T, N_g, zu_g);
  for (int i = 0; i < n; i++) {
    s->p_f[i] += (N[i] / s->area[i] - s->p_f[i]) * rel;
    pg[c->geomk[i]] += s->p_f[i] * s->area[i];
  }
  for (int k = 0; k < nk; k++) { /* SoilLaw._depth */
    double p = pg[k] / s->area_g[k], n1 = 1.0 / s->n_g[k];
    double zz, zv = pow((p > 0.0 ? p : 0.0) / kk[k], n1);
    int virgin = p > p_u[k];
    if (virgin) zz = zv;
    else {
      zz = zu_g[k] - (p_u[k] - p) / (k_u[k] > 0 ? k_u[k] : 1.0);
      if (zv > zz) zz = zv;
    }
    zz = zz > 0.0 ? zz : 0.0;
    zz = zz < 0.9 * s->D ? zz : 0.9 * s->D;
    z_g[k] = s->firm_g[k] ? 0.0 : zz;
    yielding[k] = virgin && !s->firm_g[k] && p > 0.0; /* the whole plate, its unloaded end points too */
  }
}

/* the compaction resistance (soil.py's _soil_update): each point compacts the strip from the depth the points ahead
 * of it left, or the rut of earlier passes ahead of the side's front; its wrench on the hull.  1: it is non-zero
 * somewhere */
static int compaction(const mjData* d, const ShearCtx* c, SoilCtx* s, const double* z, const double* kk,
                      const double* loaded, const double* B, const double* vh, const double* dside, const int* order,
                      const int* nside_pts, const double* prior, double* wrench) {
  int n = c->n, nb = s->nb, any = 0;
  double F[3] = {0, 0, 0}, M[3] = {0, 0, 0};
  const double* hc = d->xipos + 3 * c->hull;
  for (int sd = 0; sd < 2; sd++) {
    const int* ord = order + sd * n;
    const double* ds = dside + 3 * sd;
    double run = 0.0; /* the deepest of the points ahead */
    for (int a = 0; a < nside_pts[sd]; a++) {
      int i = ord[a], k = c->geomk[i];
      double kp = kk[k], n1 = s->n_g[k] + 1.0, zi = z[i] > 0.0 ? z[i] : 0.0, Wi = kp * pow(zi, n1) / n1, dW = 0.0;
      for (int q = 0; q < nb; q++) { /* Soil.compaction_work: k z^(n+1) / (n+1) */
        double zr = run > prior[sd * nb + q] ? run : prior[sd * nb + q];
        zr = zr > 0.0 ? zr : 0.0;
        double e = Wi - kp * pow(zr, n1) / n1;
        dW += e > 0.0 ? e : 0.0;
      }
      dW /= nb;
      double zl = loaded[i] * z[i];
      if (zl > run) run = zl;
      double sp = dot3(vh + 3 * i, ds);
      double R = s->firm_g[k] ? 0.0 : loaded[i] * s->b * dW * tanh((sp > 0 ? sp : 0) / s->v_r);
      s->resist[i] = R;
      if (R != 0.0) {
        any = 1;
        double Fr[3] = {-R * ds[0], -R * ds[1], -R * ds[2]}, rb[3], tq[3];
        for (int q = 0; q < 3; q++) rb[q] = B[3 * i + q] - hc[q];
        cross3(tq, rb, Fr);
        for (int q = 0; q < 3; q++) F[q] += Fr[q], M[q] += tq[q];
      }
    }
  }
  for (int q = 0; q < 3; q++) wrench[q] = F[q], wrench[3 + q] = M[q];
  return any;
}

/* One control period's soil update from the mean loads of its physics steps (n_acc of them, summed in c->N_acc;
 * 0: the last step's).  Writes the state (sinkage, pressure, margins, ruts into the window, rut shares) and the
 * compaction resistance's wrench on the hull.  Returns 1 when the resistance is anywhere non-zero, 0 when not,
 * -1 (nothing changed) when a cell it needs is outside the window. */
int soil_update(const mjModel* m, const mjData* d, ShearCtx* c, SoilCtx* s, double T, int n_acc, double* win,
                int W, int w0x, int w0y, double* wrench) {
  int n = c->n, nk = c->nk, nb = s->nb;
  double N[n], loaded[n], B[3 * n], h_s[n], nrm[3 * n], Q[3 * n * nb], zu[n * nb], vh[3 * n], dside[6],
      prior[2 * nb];
  int order[2 * n], nside_pts[2];
  for (int i = 0; i < n; i++) {
    N[i] = n_acc ? c->N_acc[i] / n_acc : c->N[i];
    double w = N[i] / s->N_ref;
    loaded[i] = w < 0.0 ? 0.0 : w > 1.0 ? 1.0 : w;
  }
  if (!footprints(d, c, s, win, W, w0x, w0y, loaded, B, h_s, nrm, Q, zu, vh, dside, order, nside_pts, prior))
    return -1;
  for (int i = 0; i < n; i++) c->N_acc[i] = 0.0;
  double kk[nk], z_g[nk], z[n];
  int yielding[nk];
  plates(d, c, s, T, N, zu, kk, z_g, yielding);
  for (int i = 0; i < n; i++) z[i] = z_g[c->geomk[i]];
  int any = compaction(d, c, s, z, kk, loaded, B, vh, dside, order, nside_pts, prior, wrench);
  rut_share(c, s, B, h_s, zu, loaded, dside, order, nside_pts);
  for (int i = 0; i < n; i++) { /* the ruts: the 2 x 2 cells around each yielding sub-sample raised to its depth */
    if (!yielding[c->geomk[i]]) continue;
    for (int k = 0; k < nb; k++) {
      if (!(z[i] > zu[i * nb + k])) continue;
      int ci, cj;
      double fx, fy;
      const double* qk = Q + 3 * (i * nb + k);
      stencil(s, W, w0x, w0y, qk[0], qk[1], &ci, &cj, &fx, &fy);
      for (int a = 0; a < 2; a++)
        for (int b = 0; b < 2; b++) {
          double* w = win + (size_t)(ci + a) * W + cj + b;
          if (z[i] > *w) *w = z[i];
        }
    }
  }
  double nz[nk];
  memset(nz, 0, sizeof(nz));
  for (int i = 0; i < n; i++) nz[c->geomk[i]] += nrm[3 * i + 2];
  for (int k = 0; k < nk; k++) { /* SoilLaw._set_margins */
    s->z_s[k] = z_g[k];
    if (s->hbed) s->bed[k] = nz[k] / c->kcount[k];
    s->m0[k] = m->geom_margin[c->kgeom[k]];
    s->m1[k] = s->D * s->bed[k] - z_g[k];
  }
  for (int i = 0; i < n; i++) s->z[i] = z[i];
  return any;
}
