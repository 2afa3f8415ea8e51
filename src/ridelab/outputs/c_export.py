"""An exported controller as dependency-free C99 (docs/how-to/deploy.md): its filter, gains, gate, limits and, for a
predictive law, the condensed QP and its active-set solver, with fixed-size arrays (no allocation, no library but
libm), following the timing contract of `ridelab.outputs.export`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ridelab.models.statespace import Array
from ridelab.mpc.problem import MpcProblem
from ridelab.mpc.solver import MAX_INNER, MAX_OUTER, SOFT_TOL, SWITCH_MARGIN

if TYPE_CHECKING:
    from ridelab.outputs.export import ExportedController

__all__ = [
    "c_source",
]

#: The timing contract, as written into every export.
TIMING = (
    "at t_k: sample y[k]; update x(k|k) with the innovation y - Cy x(k|k-1) - Dy u[k-1] (rows not finite or outside "
    "the gate left out; steady gain L when every row is used and the filter is steady, else the covariance recursion "
    "in Joseph form); u[k] = clip(-K x(k|k)); hold u[k] over [t_k, t_k + dt); x(k+1|k) = Ad x(k|k) + Bd u[k]"
)


def _c_array(name: str, a: Array) -> str:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    if a.size == 0:  # (C has no empty arrays: one row of zeros, never read)
        a = np.zeros((1, max(a.shape[1], 1)))
    rows = ",\n    ".join("{" + ", ".join(repr(float(x)) if np.isfinite(x) else "0.0" for x in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n    {rows}\n}};\n"


def _c_num(x: float) -> str:
    return ("INFINITY" if x > 0 else "-INFINITY") if np.isinf(x) else repr(float(x))


def c_source(e: ExportedController) -> tuple[str, str]:
    """The controller in C99: fixed-size arrays, `<name>_init` and `<name>_step(const double y[], double u[])`.

    The timing contract is the module doc's.

    Parameters
    ----------
    e : ExportedController
        The controller.

    Returns
    -------
    header : str
        `ridelab_<name>.h`.
    source : str
        `ridelab_<name>.c`.
    """
    n, m = e.Bd.shape
    p = e.Cy.shape[0]
    c = _ident(e.name)
    guard = f"RIDELAB_{c.upper()}_H"
    header = f"""/* ridelab export of controller "{e.name}" ({e.kind}), dt = {e.dt!r} s. Generated: do not edit.
 * {TIMING}
 * Sensors (y, in this order): {", ".join(f"{s} [{u}]" for s, u in zip(e.sensors, e.sensor_units, strict=True))}
 * Forces (u, in this order): {", ".join(f"{f} [N]" for f in e.forces)}
 */
#ifndef {guard}
#define {guard}

#define {c.upper()}_N_STATES {n}
#define {c.upper()}_N_SENSORS {p}
#define {c.upper()}_N_FORCES {m}

/* Start (or restart) the controller: x(0|-1) = 0, the prior covariance, no force applied yet. */
void {c}_init(void);
/* One sample: y[{p}] measured at t_k (NaN where missing) -> u[{m}], to hold until t_k + dt. Returns the rows used. */
int {c}_step(const double y[{p}], double u[{m}]);

#endif
"""
    names = ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "P_ss", "P0") if e.mpc is None else (
        "Ad", "Bd", "Cy", "Dy", "L", "Qd", "P_ss", "P0")  # (the predictive law's unconstrained gain is in its QP)
    arrays = "".join(_c_array(k, getattr(e, k)) for k in names)
    arrays += _c_array("Rv", np.asarray(e.Rv)[None, :])
    if e.mpc is None:
        law_code, law_call = "", """    for (int i = 0; i < M; ++i) { /* the linear law -K xf */
        double acc = 0.0;
        for (int q = 0; q < N; ++q) acc -= K[i][q] * xf[q];
        u_law[i] = acc;
    }"""
    else:
        law_code, law_call = _c_mpc(e.mpc), "    mpc_law(xf, u_law);"
    source = f"""/* ridelab export of controller "{e.name}": see ridelab_{c}.h. Generated: do not edit. */
#include <math.h>
#include <string.h>
#include "ridelab_{c}.h"

#define N {n}
#define P {p}
#define M {m}

{arrays}
static const double GATE = {_c_num(e.gate)};
static const int PARTIAL = {1 if e.partial else 0};
static const double FORCE_LIMIT = {_c_num(e.force_limit)};

static double xp[N];     /* x(k|k-1) */
static double Pp[N][N];  /* P(k|k-1), while in its own recursion */
static double Pf[N][N];  /* P(k|k) */
static double u_prev[M]; /* u[k-1], the force held over the last step */
static int steady;       /* 1: the steady gain (P at P_ss) */
static double tol_back;

{law_code}
static double abs_max(const double A[N][N]) {{
    double v = 0.0;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j)
            if (fabs(A[i][j]) > v) v = fabs(A[i][j]);
    return v;
}}

void {c}_init(void) {{
    memset(xp, 0, sizeof xp);{"" if e.mpc is None else chr(10) + "    mpc_init();"}
    memset(u_prev, 0, sizeof u_prev);
    memcpy(Pp, P0, sizeof Pp);
    tol_back = 1e-9 * abs_max(P_ss);
    steady = 1;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j)
            if (fabs(P0[i][j] - P_ss[i][j]) > tol_back) steady = 0;
}}

int {c}_step(const double y[P], double u[M]) {{
    double nu[P], xf[N];
    int use[P], n_use = 0, all_ok = 1;
    for (int j = 0; j < P; ++j) {{ /* innovation nu = y - Cy xp - Dy u[k-1] */
        double acc = y[j];
        for (int i = 0; i < N; ++i) acc -= Cy[j][i] * xp[i];
        for (int i = 0; i < M; ++i) acc -= Dy[j][i] * u_prev[i];
        nu[j] = isfinite(y[j]) ? acc : 0.0;
        use[j] = isfinite(y[j]);
        all_ok = all_ok && use[j];
    }}
    const double (*Pk)[N] = steady ? P_ss : (const double (*)[N])Pp;
    for (int j = 0; j < P; ++j) {{ /* S_jj = Cy_j P Cy_j' + Rv_jj, and the gate */
        double acc = Rv[0][j];
        for (int i = 0; i < N; ++i)
            for (int q = 0; q < N; ++q) acc += Cy[j][i] * Pk[i][q] * Cy[j][q];
        if (use[j] && !(nu[j] * nu[j] <= GATE * acc)) use[j] = 0;
        if (!PARTIAL && !all_ok) use[j] = 0;
        n_use += use[j];
    }}
    if (steady && n_use == P) {{ /* the steady gain */
        for (int i = 0; i < N; ++i) {{
            double acc = xp[i];
            for (int j = 0; j < P; ++j) acc += L[i][j] * nu[j];
            xf[i] = acc;
        }}
    }} else {{ /* its own recursion: the used rows one after the other, Joseph form expanded */
        if (steady) {{ memcpy(Pp, P_ss, sizeof Pp); steady = 0; }}
        double dx[N], h[N], g[N], T[N];
        memcpy(Pf, Pp, sizeof Pf);
        for (int i = 0; i < N; ++i) dx[i] = 0.0;
        for (int a = 0; a < P; ++a) {{
            if (!use[a]) continue;
            double s = Rv[0][a], e = nu[a];
            for (int i = 0; i < N; ++i) {{
                double acc = 0.0;
                for (int q = 0; q < N; ++q) acc += Cy[a][q] * Pf[q][i];
                h[i] = acc;
            }}
            for (int i = 0; i < N; ++i) {{ s += Cy[a][i] * h[i]; e -= Cy[a][i] * dx[i]; }}
            for (int i = 0; i < N; ++i) {{ g[i] = h[i] / s; T[i] = s * g[i] - h[i]; dx[i] += g[i] * e; }}
            for (int i = 0; i < N; ++i)
                for (int q = 0; q < N; ++q) Pf[i][q] += g[i] * T[q] - h[i] * g[q];
        }}
        for (int i = 0; i < N; ++i) xf[i] = xp[i] + dx[i];
    }}
    double u_law[M];
{law_call}
    for (int i = 0; i < M; ++i) {{ /* u = clip(the law's force) */
        double acc = u_law[i];
        if (acc > FORCE_LIMIT) acc = FORCE_LIMIT;
        if (acc < -FORCE_LIMIT) acc = -FORCE_LIMIT;
        u[i] = acc;
        u_prev[i] = acc;
    }}
    for (int i = 0; i < N; ++i) {{ /* x(k+1|k) = Ad xf + Bd u */
        double acc = 0.0;
        for (int q = 0; q < N; ++q) acc += Ad[i][q] * xf[q];
        for (int q = 0; q < M; ++q) acc += Bd[i][q] * u[q];
        xp[i] = acc;
    }}
    if (!steady) {{ /* P(k+1|k) = Ad Pf Ad' + Qd (symmetrised), back to steady at the fixed point */
        static double AP[N][N];
        double dev = 0.0;
        for (int i = 0; i < N; ++i)
            for (int q = 0; q < N; ++q) {{
                double acc = 0.0;
                for (int r = 0; r < N; ++r) acc += Ad[i][r] * Pf[r][q];
                AP[i][q] = acc;
            }}
        for (int i = 0; i < N; ++i)
            for (int q = 0; q < N; ++q) {{
                double acc = Qd[i][q];
                for (int r = 0; r < N; ++r) acc += AP[i][r] * Ad[q][r];
                Pp[i][q] = acc;
            }}
        for (int i = 0; i < N; ++i)
            for (int q = i + 1; q < N; ++q) {{
                double v = 0.5 * (Pp[i][q] + Pp[q][i]);
                Pp[i][q] = v;
                Pp[q][i] = v;
            }}
        for (int i = 0; i < N; ++i)
            for (int q = 0; q < N; ++q)
                if (fabs(Pp[i][q] - P_ss[i][q]) > dev) dev = fabs(Pp[i][q] - P_ss[i][q]);
        if (dev <= tol_back) steady = 1;
    }}
    return n_use;
}}
"""
    return header, source


def _c_mpc(q: MpcProblem) -> str:
    """The C99 of a predictive law (`ridelab.mpc.solver.solve_compiled`, the same algorithm, order of operations and
    iteration caps): `mpc_init()` and `mpc_law(xf, u)`, the first move of the QP at `x(k|k)`.
    """
    nz, ns = q.H.shape[0], q.c_lo.shape[0]
    arrays = "".join(_c_array(f"Q_{k}", getattr(q, k)) for k in ("H", "Hinv", "F", "G", "A_soft", "B_soft"))
    arrays += "".join(f"static const double Q_{k}[{max(ns, 1) if k != 'lo' and k != 'hi' else nz}] = {{"
                      + ", ".join(_c_num(v) for v in (getattr(q, k) if getattr(q, k).size else [0.0])) + "};\n"
                      for k in ("lo", "hi", "c_lo", "c_hi", "rho", "reach"))  # fmt: skip
    rows = ", ".join(q.labels) or "none"
    return f"""/* the predictive law: the condensed QP of ridelab.mpc (horizon {q.horizon}, soft rows {rows}) */
#define NZ {nz}
#define NS {ns}
#define NSA {max(ns, 1)}
#define RPS {max(q.rows_per_step, 1)}
#define MAX_INNER {MAX_INNER}
#define MAX_OUTER {MAX_OUTER}
#define SOFT_TOL {SOFT_TOL!r}
#define SWITCH_MARGIN {SWITCH_MARGIN}
{arrays}
static double q_z[NZ];            /* the previous sample's moves */
static signed char q_W[NZ];       /* its bounds held: -1 lower, +1 upper */
static signed char q_V[NSA];      /* its penalised soft rows: -1 below, +1 above */
static int q_warm;
static double q_Hv[NZ][NZ], q_C[NZ][NZ], q_qv[NZ], q_qpen[NZ], q_rhs[NZ], q_zt[NZ], q_zu[NZ], q_mu[NZ], q_dinv[NZ];
static double q_blo[NSA], q_bhi[NSA], q_sr[NSA];
static int q_idx[NZ], q_idx_a[NZ];

static void mpc_init(void) {{
    memset(q_z, 0, sizeof q_z);
    memset(q_W, 0, sizeof q_W);
    memset(q_V, 0, sizeof q_V);
    q_warm = 0;
}}

static int chol_rows(const double Mx[NZ][NZ], const int *idx, int start, int n) {{ /* rows start..n-1 of q_C */
    for (int a = start; a < n; ++a) {{
        int ia = idx[a];
        for (int b = 0; b <= a; ++b) {{
            double acc = Mx[ia][idx[b]];
            for (int r = 0; r < b; ++r) acc -= q_C[a][r] * q_C[b][r];
            if (a == b) {{
                if (acc <= 0.0) return 0;
                double d = sqrt(acc);
                q_C[a][a] = d;
                q_dinv[a] = 1.0 / d;
            }} else {{
                q_C[a][b] = acc * q_dinv[b];
            }}
        }}
    }}
    return 1;
}}

static void chol_delete(int *idx, int n, int p) {{ /* variable p leaves the factor (Givens rotations) */
    for (int i = p; i < n - 1; ++i) {{
        idx[i] = idx[i + 1];
        for (int k = 0; k < i + 2; ++k) q_C[i][k] = q_C[i + 1][k];
    }}
    for (int k = p; k < n - 1; ++k) {{
        double a = q_C[k][k], b = q_C[k][k + 1];
        double r = sqrt(a * a + b * b), c = a / r, s = b / r;
        for (int i = k; i < n - 1; ++i) {{
            double t1 = q_C[i][k], t2 = q_C[i][k + 1];
            q_C[i][k] = c * t1 + s * t2;
            q_C[i][k + 1] = c * t2 - s * t1;
        }}
        q_C[k][k + 1] = 0.0;
        q_dinv[k] = 1.0 / q_C[k][k];
    }}
}}

static void chol_solve(int nf, const double *b, double *x) {{
    for (int i = 0; i < nf; ++i) {{
        double acc = b[i];
        for (int r = 0; r < i; ++r) acc -= q_C[i][r] * x[r];
        x[i] = acc * q_dinv[i];
    }}
    for (int i = nf - 1; i >= 0; --i) {{
        double acc = x[i];
        for (int r = i + 1; r < nf; ++r) acc -= q_C[r][i] * x[r];
        x[i] = acc * q_dinv[i];
    }}
}}

/* move the variable at p of src to the end of dst, keeping the factor of the block it is of (ridelab.mpc.solver._transfer) */
static int transfer(int *src, int n_src, int p, int *dst, int n_dst, int factored, const double Mx[NZ][NZ]) {{
    int j = src[p];
    if (factored == 1) chol_delete(src, n_src, p);
    else for (int i = p; i < n_src - 1; ++i) src[i] = src[i + 1];
    dst[n_dst] = j;
    return factored != 2 || chol_rows(Mx, dst, n_dst, n_dst + 1);
}}

/* the primal active-set method on the box (ridelab.mpc.solver.box_qp: the factor updated as the sets change); returns 1
   when converged */
static int box_qp(const double Hm[NZ][NZ], const double *qv, int use_inverse, int *iters) {{
    double *z = q_z;
    int nf = 0, na = 0;
    for (int i = 0; i < NZ; ++i) {{
        if (q_W[i] < 0) z[i] = Q_lo[i];
        else if (q_W[i] > 0) z[i] = Q_hi[i];
        else z[i] = fmin(fmax(z[i], Q_lo[i]), Q_hi[i]);
        if (q_W[i] == 0) q_idx[nf++] = i;
        else q_idx_a[na++] = i;
    }}
    double q_max = 0.0, h_max = 0.0, z_max = 0.0;
    for (int i = 0; i < NZ; ++i) {{
        q_max = fmax(q_max, fabs(qv[i]));
        h_max = fmax(h_max, Hm[i][i]);
        z_max = fmax(z_max, fabs(z[i]));
    }}
    double tol = 1e-12 * (q_max + NZ * h_max * z_max) + 1e-300;
    int schur = use_inverse && na <= nf, fresh = 1;
    for (int it = 0; it < MAX_INNER; ++it) {{
        if (use_inverse && !fresh && ((schur && na > nf + SWITCH_MARGIN) || (!schur && nf > na + SWITCH_MARGIN))) {{
            schur = !schur;
            fresh = 1;
        }}
        if (fresh) {{
            if (schur) {{
                if (na > 0 && !chol_rows(Q_Hinv, q_idx_a, 0, na)) {{ *iters += it + 1; return 0; }}
            }} else if (nf > 0 && !chol_rows(Hm, q_idx, 0, nf)) {{
                *iters += it + 1;
                return 0;
            }}
            fresh = 0;
        }}
        if (schur) {{
            for (int a = 0; a < na; ++a) q_rhs[a] = z[q_idx_a[a]] - q_zu[q_idx_a[a]];
            chol_solve(na, q_rhs, q_mu);
            for (int f = 0; f < nf; ++f) {{
                int i = q_idx[f];
                double acc = q_zu[i];
                for (int a = 0; a < na; ++a) acc += Q_Hinv[i][q_idx_a[a]] * q_mu[a];
                q_zt[f] = acc;
            }}
        }} else {{
            for (int f = 0; f < nf; ++f) {{
                int i = q_idx[f];
                double acc = -qv[i];
                for (int a = 0; a < na; ++a) acc -= Hm[i][q_idx_a[a]] * z[q_idx_a[a]];
                q_rhs[f] = acc;
            }}
            chol_solve(nf, q_rhs, q_zt);
        }}
        double alpha = 1.0;
        int block = -1, side = 0;
        for (int f = 0; f < nf; ++f) {{
            int i = q_idx[f];
            double d = q_zt[f] - z[i];
            if (d > 0.0 && z[i] + d > Q_hi[i]) {{
                double t = (Q_hi[i] - z[i]) / d;
                if (t < alpha) {{ alpha = t; block = f; side = 1; }}
            }} else if (d < 0.0 && z[i] + d < Q_lo[i]) {{
                double t = (Q_lo[i] - z[i]) / d;
                if (t < alpha) {{ alpha = t; block = f; side = -1; }}
            }}
        }}
        for (int f = 0; f < nf; ++f) {{
            int i = q_idx[f];
            z[i] += alpha * (q_zt[f] - z[i]);
        }}
        if (block >= 0) {{ /* hold the bound met */
            int j = q_idx[block];
            q_W[j] = (signed char)side;
            z[j] = side > 0 ? Q_hi[j] : Q_lo[j];
            int ok = transfer(q_idx, nf, block, q_idx_a, na, schur ? 2 : 1, Q_Hinv);
            nf -= 1;
            na += 1;
            if (!ok) {{ *iters += it + 1; return 0; }}
            continue;
        }}
        double worst = -tol;
        int aw = -1;
        for (int a = 0; a < na; ++a) {{
            int j = q_idx_a[a];
            double g;
            if (schur) {{
                g = q_mu[a];
            }} else {{
                g = qv[j];
                for (int i = 0; i < NZ; ++i) g += Hm[j][i] * z[i];
            }}
            double lam = q_W[j] < 0 ? g : -g;
            if (lam < worst) {{ worst = lam; aw = a; }}
        }}
        if (aw < 0) {{ *iters += it + 1; return 1; }}
        q_W[q_idx_a[aw]] = 0; /* free the bound */
        int ok = transfer(q_idx_a, na, aw, q_idx, nf, schur ? 1 : 2, Hm);
        na -= 1;
        nf += 1;
        if (!ok) {{ *iters += it + 1; return 0; }}
    }}
    *iters += MAX_INNER;
    return 0;
}}

static int soft_rows(const double *zz) {{ /* q_sr: each row's signed excess beyond its limits */
    int any = 0;
    for (int r = 0; r < NS; ++r) {{
        if (q_bhi[r] >= Q_reach[r] && q_blo[r] <= -Q_reach[r]) {{ q_sr[r] = 0.0; continue; }} /* out of reach */
        int m = (r / RPS + 1) * M;
        double acc = 0.0;
        for (int j = 0; j < m; ++j) acc += Q_A_soft[r][j] * zz[j];
        double e = acc > q_bhi[r] ? acc - q_bhi[r] : (acc < q_blo[r] ? acc - q_blo[r] : 0.0);
        q_sr[r] = e;
        any = any || e != 0.0;
    }}
    return any;
}}

/* u = the first move of the QP's minimiser at the estimate xf (ridelab.mpc.solver.solve_compiled) */
static void mpc_law(const double xf[N], double u[M]) {{
    int feasible = 1;
    for (int i = 0; i < NZ; ++i) {{
        double acc = 0.0;
        for (int j = 0; j < N; ++j) acc += Q_G[i][j] * xf[j];
        q_zu[i] = acc;
        feasible = feasible && Q_lo[i] <= acc && acc <= Q_hi[i];
    }}
    for (int i = 0; i < NS; ++i) {{
        double acc = 0.0;
        for (int j = 0; j < N; ++j) acc += Q_B_soft[i][j] * xf[j];
        q_blo[i] = Q_c_lo[i] - acc;
        q_bhi[i] = Q_c_hi[i] - acc;
    }}
    if (feasible && NS > 0) feasible = !soft_rows(q_zu);
    if (feasible) {{
        memcpy(q_z, q_zu, sizeof q_z);
        memset(q_W, 0, sizeof q_W);
        memset(q_V, 0, sizeof q_V);
    }} else {{
        for (int i = 0; i < NZ; ++i) {{
            double acc = 0.0;
            for (int j = 0; j < N; ++j) acc += Q_F[i][j] * xf[j];
            q_qv[i] = acc;
        }}
        if (q_warm) {{ /* shift by one move, the sets with it */
            for (int i = 0; i < NZ - M; ++i) {{ q_z[i] = q_z[i + M]; q_W[i] = q_W[i + M]; }}
            for (int i = 0; i < NS - RPS; ++i) q_V[i] = q_V[i + RPS];
        }} else {{
            memcpy(q_z, q_zu, sizeof q_z);
            memset(q_W, 0, sizeof q_W);
            memset(q_V, 0, sizeof q_V);
        }}
        double scale_b = 0.0;
        for (int i = 0; i < NS; ++i) {{
            if (isfinite(q_blo[i])) scale_b = fmax(scale_b, fabs(q_blo[i]));
            if (isfinite(q_bhi[i])) scale_b = fmax(scale_b, fabs(q_bhi[i]));
        }}
        int iters = 0;
        for (int outer = 0; outer < MAX_OUTER; ++outer) {{
            int penalised = 0, ok;
            for (int r = 0; r < NS; ++r) penalised = penalised || q_V[r] != 0;
            if (penalised) {{
                for (int i = 0; i < NZ; ++i) {{
                    q_qpen[i] = q_qv[i];
                    for (int j = 0; j < NZ; ++j) q_Hv[i][j] = Q_H[i][j];
                }}
                for (int r = 0; r < NS; ++r) {{
                    if (q_V[r] == 0) continue;
                    double w = Q_rho[r], b = q_V[r] > 0 ? q_bhi[r] : q_blo[r];
                    for (int i = 0; i < NZ; ++i) {{
                        double wa = w * Q_A_soft[r][i];
                        q_qpen[i] -= wa * b;
                        for (int j = 0; j < NZ; ++j) q_Hv[i][j] += wa * Q_A_soft[r][j];
                    }}
                }}
                ok = box_qp((const double (*)[NZ])q_Hv, q_qpen, 0, &iters);
            }} else {{
                ok = box_qp(Q_H, q_qv, 1, &iters);
            }}
            int changed = 0;
            if (NS > 0) {{
                soft_rows(q_z);
                double tol = SOFT_TOL * scale_b;
                for (int r = 0; r < NS; ++r) {{
                    double e = q_sr[r];
                    signed char v = e > 0.0 ? 1 : (e < 0.0 ? -1 : 0);
                    if (v == 0 && q_V[r] != 0) {{ /* at its limit: stays penalised (to rounding) */
                        int m = (r / RPS + 1) * M;
                        double acc = 0.0;
                        for (int j = 0; j < m; ++j) acc += Q_A_soft[r][j] * q_z[j];
                        double gap = q_V[r] > 0 ? acc - q_bhi[r] : q_blo[r] - acc;
                        v = gap > -tol ? q_V[r] : 0;
                    }}
                    if (v != q_V[r]) {{ changed = 1; q_V[r] = v; }}
                }}
            }}
            if (!changed && ok) break;
        }}
    }}
    q_warm = 1;
    for (int i = 0; i < M; ++i) u[i] = q_z[i];
}}
"""


def _ident(name: str) -> str:
    """A C identifier from a controller name (letters, digits, `_`)."""
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out and not out[0].isdigit() else f"c_{out}"
