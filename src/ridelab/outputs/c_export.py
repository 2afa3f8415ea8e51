"""An exported controller as dependency-free C99 (docs/how-to/deploy.md): its filter, gains, gate, limits and, for a
predictive law, the condensed QP and its active-set solver, with fixed-size arrays (no allocation, no library but
libm), following the timing contract of `ridelab.outputs.export`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ridelab.models.statespace import Array
from ridelab.mpc.problem import MpcProblem
from ridelab.mpc.solver import MAX_INNER, MU_TOL, PIVOT_TOL, REFINE, REFINE_TOL, STEP_TOL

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
        law_code, law_call = _c_mpc(e.mpc), "    mpc_law(xf, u_prev, u_law);"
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


def _c_vec(name: str, v: Array, kind: str = "double") -> str:
    """A C array of a vector (one entry at least: C has no empty arrays)."""
    vals = list(v) if v.size else [0]
    text = ", ".join(str(int(x)) if kind == "int" else _c_num(float(x)) for x in vals)
    return f"static const {kind} {name}[{len(vals)}] = {{{text}}};\n"


def _c_mpc(q: MpcProblem) -> str:
    """The C99 of a predictive law (`ridelab.mpc.solver.solve_compiled`, the same algorithm, order of operations,
    tolerances and iteration cap): `mpc_init()` and `mpc_law(xf, u_prev, u)`, the first move of the QP at `x(k|k)`
    with the forces `u_prev` applied over the previous step.
    """
    nz, ns, nd = q.H.shape[0], q.c_lo.shape[0], q.d_hi.shape[0]
    nw = nz + ns
    arrays = "".join(_c_array(f"Q_{k}", getattr(q, k)) for k in ("Hw", "Mw", "Gw", "H", "F"))
    arrays += _c_array("Q_A_s", q.A_soft if ns else np.zeros((1, nz)))
    arrays += _c_array("Q_B_s", q.B_soft if ns else np.zeros((1, q.F.shape[1])))
    arrays += _c_vec("Q_lo", q.lo) + _c_vec("Q_hi", q.hi) + _c_vec("Q_c_lo", q.c_lo) + _c_vec("Q_c_hi", q.c_hi)
    arrays += _c_vec("Q_dp", q.d_plus, "int") + _c_vec("Q_dm", q.d_minus, "int") + _c_vec("Q_dhi", q.d_hi)
    arrays += _c_vec("Q_sidx", q.shift_index, "int") + _c_vec("Q_sw", q.shift_weight)
    rows = ", ".join(q.labels) or "none"
    return f"""/* the predictive law: the condensed QP of ridelab.mpc (horizon {q.horizon} steps, {len(q.knots)} free moves,
   soft rows {rows}, rate rows {nd}); its variables w = [z; s], the moves and the soft rows' values */
#define NZ {nz}
#define NS {ns}
#define NW {nw}
#define ND {nd}
#define NH {nw + nd}
#define NB {len(q.knots)}
#define RPS {q.rows_per_step}
#define RPS1 {max(q.rows_per_step, 1)}
#define MAX_INNER {MAX_INNER}
#define PIVOT_TOL {PIVOT_TOL!r}
#define STEP_TOL {STEP_TOL!r}
#define MU_TOL {MU_TOL!r}
#define REFINE {REFINE}
#define REFINE_TOL {REFINE_TOL!r}
static const double RATE_STEP = {_c_num(q.rate_step)};
{arrays}
static double q_w[NW];            /* the previous sample's solution */
static signed char q_W[NH];       /* its rows held: -1 lower, +1 upper */
static int q_warm;
static double q_C[NW][NW], q_MA[NW][NW], q_dinv[NW], q_rhs[NW], q_mu[NW], q_zt[NW], q_dv[NW], q_wu[NW];
static double q_lok[NW], q_hik[NW], q_wp[NW], q_sb[NS > 0 ? NS : 1], q_qz[NZ];
static signed char q_Wp[NH];
static int q_act[NW], q_idx[NW], q_held[NW];

static void mpc_init(void) {{
    memset(q_w, 0, sizeof q_w);
    memset(q_W, 0, sizeof q_W);
    q_warm = 0;
}}

static double row_dot(int r, const double *v) {{ /* a_r' v (ridelab.mpc.solver._dot) */
    return r < NW ? v[r] : v[Q_dp[r - NW]] - v[Q_dm[r - NW]];
}}

static double row_bound(int r, int side) {{
    if (r < NW) return side < 0 ? q_lok[r] : q_hik[r];
    return side < 0 ? -Q_dhi[r - NW] : Q_dhi[r - NW];
}}

static void m_times(int r, double *out) {{ /* out = Mw a_r */
    if (r < NW) {{
        for (int i = 0; i < NW; ++i) out[i] = Q_Mw[r][i];
    }} else {{
        int p = Q_dp[r - NW], m = Q_dm[r - NW];
        for (int i = 0; i < NW; ++i) out[i] = Q_Mw[p][i] - Q_Mw[m][i];
    }}
}}

static double grad_scale(int i) {{
    double acc = 0.0;
    for (int j = 0; j < NW; ++j) acc += fabs(Q_Hw[i][j]) * (fabs(q_w[j]) + fabs(q_wu[j]));
    return acc;
}}

static int chol_append(int n, const double *s, double s_nn) {{
    double acc = s_nn;
    for (int b = 0; b < n; ++b) {{
        double v = s[b];
        for (int r = 0; r < b; ++r) v -= q_C[n][r] * q_C[b][r];
        v *= q_dinv[b];
        q_C[n][b] = v;
        acc -= v * v;
    }}
    if (!(acc > PIVOT_TOL * fabs(s_nn))) return 0;
    double d = sqrt(acc);
    q_C[n][n] = d;
    q_dinv[n] = 1.0 / d;
    return 1;
}}

static void chol_drop(int *idx, int n, int p) {{ /* row p leaves the factor (Givens rotations) */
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

static void chol_delete(int n, int p) {{ /* and its row of q_MA */
    for (int i = p; i < n - 1; ++i)
        for (int k = 0; k < NW; ++k) q_MA[i][k] = q_MA[i + 1][k];
    chol_drop(q_act, n, p);
}}

static void chol_solve(int n, const double *b, double *x) {{
    for (int i = 0; i < n; ++i) {{
        double acc = b[i];
        for (int r = 0; r < i; ++r) acc -= q_C[i][r] * x[r];
        x[i] = acc * q_dinv[i];
    }}
    for (int i = n - 1; i >= 0; --i) {{
        double acc = x[i];
        for (int r = i + 1; r < n; ++r) acc -= q_C[r][i] * x[r];
        x[i] = acc * q_dinv[i];
    }}
}}

static int join(int r, int na) {{ /* row r joins the factor as its na-th; 0 if it depends on the rows held */
    m_times(r, q_MA[na]);
    for (int k = 0; k < na; ++k) q_rhs[k] = row_dot(q_act[k], q_MA[na]);
    if (!chol_append(na, q_rhs, row_dot(r, q_MA[na]))) return 0;
    q_act[na] = r;
    return 1;
}}

/* the primal active-set method in the range space (ridelab.mpc.solver.active_set_qp); returns 1 at the minimiser */
static int active_set(void) {{
    int na = 0;
    for (int r = 0; r < NH; ++r) {{
        if (q_W[r] == 0) continue;
        if (na >= NW || !join(r, na)) q_W[r] = 0;
        else ++na;
    }}
    for (int it = 0; it < MAX_INNER; ++it) {{
        for (int k = 0; k < na; ++k) {{
            int r = q_act[k];
            q_rhs[k] = row_bound(r, q_W[r]) - row_dot(r, q_wu);
        }}
        chol_solve(na, q_rhs, q_mu);
        for (int i = 0; i < NW; ++i) q_zt[i] = q_wu[i];
        for (int k = 0; k < na; ++k)
            for (int i = 0; i < NW; ++i) q_zt[i] += q_MA[k][i] * q_mu[k];
        for (int rep = 0; rep < REFINE; ++rep) {{
            double off = 0.0;
            for (int k = 0; k < na; ++k) {{
                int r = q_act[k];
                q_rhs[k] = row_bound(r, q_W[r]) - row_dot(r, q_zt);
                off = fmax(off, r < NW ? fabs(q_rhs[k]) / (fabs(q_zt[r]) + 1.0) : fabs(q_rhs[k]) / (Q_dhi[r - NW] + 1.0));
            }}
            if (off <= REFINE_TOL) break;
            chol_solve(na, q_rhs, q_dv);
            for (int k = 0; k < na; ++k) {{
                q_mu[k] += q_dv[k];
                for (int i = 0; i < NW; ++i) q_zt[i] += q_MA[k][i] * q_dv[k];
            }}
        }}
        double z_max = 0.0;
        for (int i = 0; i < NW; ++i) {{
            q_dv[i] = q_zt[i] - q_w[i];
            z_max = fmax(z_max, fmax(fabs(q_zt[i]), fabs(q_w[i])));
        }}
        double alpha = 1.0, ad_tol = STEP_TOL * z_max;
        int block = -1, side = 0;
        for (int r = 0; r < NH; ++r) {{
            if (q_W[r] != 0) continue;
            double ad = row_dot(r, q_dv);
            if (ad > ad_tol) {{
                double ub = row_bound(r, 1), v = row_dot(r, q_w);
                if (v + ad > ub) {{
                    double t = fmax((ub - v) / ad, 0.0);
                    if (t < alpha) {{ alpha = t; block = r; side = 1; }}
                }}
            }} else if (ad < -ad_tol) {{
                double lb = row_bound(r, -1), v = row_dot(r, q_w);
                if (v + ad < lb) {{
                    double t = fmax((lb - v) / ad, 0.0);
                    if (t < alpha) {{ alpha = t; block = r; side = -1; }}
                }}
            }}
        }}
        if (block >= 0) {{ /* hold the row met */
            for (int i = 0; i < NW; ++i) q_w[i] += alpha * q_dv[i];
            if (block < NW) q_w[block] = side > 0 ? q_hik[block] : q_lok[block];
            if (na >= NW || !join(block, na)) return 0;
            q_W[block] = (signed char)side;
            ++na;
            continue;
        }}
        memcpy(q_w, q_zt, sizeof q_w);
        for (int k = 0; k < na; ++k) {{ /* the bounds held, exactly */
            int r = q_act[k];
            if (r < NW) q_w[r] = q_W[r] < 0 ? q_lok[r] : q_hik[r];
        }}
        double worst = 0.0;
        int kw = -1;
        for (int k = 0; k < na; ++k) {{
            int r = q_act[k];
            double lk = q_W[r] < 0 ? q_mu[k] : -q_mu[k];
            if (lk < 0.0) {{
                double gs = r < NW ? grad_scale(r) : grad_scale(Q_dp[r - NW]) + grad_scale(Q_dm[r - NW]);
                double rel = lk / (gs + 1e-300);
                if (rel < -MU_TOL && rel < worst) {{ worst = rel; kw = k; }}
            }}
        }}
        if (kw < 0) return 1;
        q_W[q_act[kw]] = 0; /* free the row */
        chol_delete(na, kw);
        --na;
    }}
    return 0;
}}

static double soft_row(int r, const double *v, double c0) {{ /* c0 + A_s[r] v over its knots (_soft_row) */
    double acc = c0;
    int m = (r / RPS1 + 1) * M < NZ ? (r / RPS1 + 1) * M : NZ;
    for (int j = 0; j < m; ++j) acc += Q_A_s[r][j] * v[j];
    return acc;
}}

static int free_join(int j, int nf) {{ /* move j joins the free block's factor (ridelab.mpc.solver._free_join) */
    for (int k = 0; k < nf; ++k) q_rhs[k] = Q_H[j][q_idx[k]];
    if (!chol_append(nf, q_rhs, Q_H[j][j])) return 0;
    q_idx[nf] = j;
    return 1;
}}

/* the moves' free block while no soft row is held and there is no rate row (ridelab.mpc.solver.free_block_qp):
   1 the minimiser, 2 handed over to the range space, 0 at the cap */
static int free_block(void) {{
    int nf = 0, na = 0;
    for (int i = 0; i < NZ; ++i)
        if (q_W[i] != 0) {{ q_w[i] = q_W[i] < 0 ? q_lok[i] : q_hik[i]; q_held[na++] = i; }}
    for (int r = 0; r < NS; ++r) {{
        double v = soft_row(r, q_w, q_sb[r]);
        if (v < q_lok[NZ + r] || v > q_hik[NZ + r]) return 2;
        q_w[NZ + r] = v;
    }}
    for (int i = 0; i < NZ; ++i)
        if (q_W[i] == 0) {{ if (!free_join(i, nf)) return 0; ++nf; }}
    for (int it = 0; it < MAX_INNER; ++it) {{
        for (int f = 0; f < nf; ++f) {{
            int i = q_idx[f];
            double acc = -q_qz[i];
            for (int a = 0; a < na; ++a) acc -= Q_H[i][q_held[a]] * q_w[q_held[a]];
            q_rhs[f] = acc;
        }}
        chol_solve(nf, q_rhs, q_dv);
        double z_max = 0.0;
        for (int i = 0; i < NZ; ++i) q_zt[i] = q_w[i];
        for (int f = 0; f < nf; ++f) q_zt[q_idx[f]] = q_dv[f];
        for (int i = 0; i < NZ; ++i) {{
            q_dv[i] = q_zt[i] - q_w[i];
            z_max = fmax(z_max, fmax(fabs(q_zt[i]), fabs(q_w[i])));
        }}
        double alpha = 1.0, ad_tol = STEP_TOL * z_max;
        int block = -1, side = 0;
        for (int f = 0; f < nf; ++f) {{
            int i = q_idx[f];
            double d = q_dv[i];
            if (d > ad_tol && q_w[i] + d > q_hik[i]) {{
                double t = fmax((q_hik[i] - q_w[i]) / d, 0.0);
                if (t < alpha) {{ alpha = t; block = i; side = 1; }}
            }} else if (d < -ad_tol && q_w[i] + d < q_lok[i]) {{
                double t = fmax((q_lok[i] - q_w[i]) / d, 0.0);
                if (t < alpha) {{ alpha = t; block = i; side = -1; }}
            }}
        }}
        for (int r = 0; r < NS; ++r) {{
            double ad = soft_row(r, q_dv, 0.0), v = q_w[NZ + r];
            if (ad > 0.0 && v + ad > q_hik[NZ + r]) {{
                double t = fmax((q_hik[NZ + r] - v) / ad, 0.0);
                if (t < alpha) {{ alpha = t; block = NZ + r; side = 1; }}
            }} else if (ad < 0.0 && v + ad < q_lok[NZ + r]) {{
                double t = fmax((q_lok[NZ + r] - v) / ad, 0.0);
                if (t < alpha) {{ alpha = t; block = NZ + r; side = -1; }}
            }}
        }}
        if (block >= 0) {{
            for (int i = 0; i < NZ; ++i) q_w[i] += alpha * q_dv[i];
            for (int r = 0; r < NS; ++r) q_w[NZ + r] = soft_row(r, q_w, q_sb[r]);
            q_w[block] = side > 0 ? q_hik[block] : q_lok[block];
            q_W[block] = (signed char)side;
            if (block >= NZ) return 2;
            for (int f = 0; f < nf; ++f)
                if (q_idx[f] == block) {{ chol_drop(q_idx, nf, f); break; }}
            --nf;
            q_held[na++] = block;
            continue;
        }}
        for (int i = 0; i < NZ; ++i) q_w[i] = q_zt[i];
        for (int r = 0; r < NS; ++r) q_w[NZ + r] = soft_row(r, q_w, q_sb[r]);
        double worst = 0.0;
        int aw = -1;
        for (int a = 0; a < na; ++a) {{
            int j = q_held[a];
            double g = q_qz[j], gs = 0.0;
            for (int i = 0; i < NZ; ++i) {{
                g += Q_H[j][i] * q_w[i];
                gs += fabs(Q_H[j][i]) * (fabs(q_w[i]) + fabs(q_wu[i]));
            }}
            double lk = q_W[j] < 0 ? g : -g, rel = lk / (gs + 1e-300);
            if (rel < -MU_TOL && rel < worst) {{ worst = rel; aw = a; }}
        }}
        if (aw < 0) return 1;
        int j = q_held[aw];
        q_W[j] = 0;
        for (int a = aw; a < na - 1; ++a) q_held[a] = q_held[a + 1];
        --na;
        if (!free_join(j, nf)) return 0;
        ++nf;
    }}
    return 0;
}}

static int rows_met(const double *w) {{
    for (int i = 0; i < NW; ++i)
        if (!(q_lok[i] <= w[i] && w[i] <= q_hik[i])) return 0;
    for (int d = 0; d < ND; ++d)
        if (fabs(w[Q_dp[d]] - w[Q_dm[d]]) > Q_dhi[d]) return 0;
    return 1;
}}

/* u = the first move of the QP's minimiser at the estimate xf, u_prev the forces applied over the last step
   (ridelab.mpc.solver.solve_compiled) */
static void mpc_law(const double xf[N], const double u_prev_k[M], double u[M]) {{
    for (int i = 0; i < NZ; ++i) {{ q_lok[i] = Q_lo[i]; q_hik[i] = Q_hi[i]; }}
    for (int i = 0; i < M; ++i) {{ /* the first move within RATE_STEP of the force applied */
        q_lok[i] = fmax(Q_lo[i], u_prev_k[i] - RATE_STEP);
        q_hik[i] = fmin(Q_hi[i], u_prev_k[i] + RATE_STEP);
    }}
    for (int r = 0; r < NS; ++r) {{ q_lok[NZ + r] = Q_c_lo[r]; q_hik[NZ + r] = Q_c_hi[r]; }}
    for (int i = 0; i < NW; ++i) {{
        double acc = 0.0;
        for (int j = 0; j < N; ++j) acc += Q_Gw[i][j] * xf[j];
        q_wu[i] = acc;
    }}
    if (rows_met(q_wu)) {{
        memcpy(q_w, q_wu, sizeof q_w);
        memset(q_W, 0, sizeof q_W);
    }} else {{
        for (int r = 0; r < NS; ++r) {{
            double acc = 0.0;
            for (int j = 0; j < N; ++j) acc += Q_B_s[r][j] * xf[j];
            q_sb[r] = acc;
        }}
        if (q_warm) {{ /* the previous plan one step on (ridelab.mpc.solver._shift) */
            memcpy(q_wp, q_w, sizeof q_wp);
            memcpy(q_Wp, q_W, sizeof q_Wp);
            memset(q_W, 0, sizeof q_W);
            for (int b = 0; b < NB; ++b) {{
                int i = Q_sidx[b];
                double f = Q_sw[b];
                for (int a = 0; a < M; ++a) {{
                    if (f == 0.0) {{
                        q_w[b * M + a] = q_wp[i * M + a];
                        q_W[b * M + a] = q_Wp[i * M + a];
                    }} else {{
                        q_w[b * M + a] = (1.0 - f) * q_wp[i * M + a] + f * q_wp[(i + 1) * M + a];
                    }}
                }}
                if (f == 0.0)
                    for (int k = 0; k < RPS; ++k) q_W[NZ + b * RPS + k] = q_Wp[NZ + i * RPS + k];
                if (ND > 0 && b > 0 && f == 0.0 && Q_sw[b - 1] == 0.0 && Q_sidx[b - 1] == i - 1)
                    for (int a = 0; a < M; ++a) q_W[NW + (b - 1) * M + a] = q_Wp[NW + (i - 1) * M + a];
            }}
        }} else {{
            memcpy(q_w, q_wu, sizeof q_w);
            memset(q_W, 0, sizeof q_W);
        }}
        for (int i = 0; i < NZ; ++i) q_w[i] = fmin(fmax(q_w[i], q_lok[i]), q_hik[i]); /* feasible (_project) */
        for (int d = 0; d < ND; ++d) {{
            int p = Q_dp[d], m = Q_dm[d];
            q_w[p] = fmin(fmax(q_w[p], fmax(q_lok[p], q_w[m] - Q_dhi[d])), fmin(q_hik[p], q_w[m] + Q_dhi[d]));
        }}
        for (int r = 0; r < NS; ++r) q_w[NZ + r] = fmin(fmax(soft_row(r, q_w, q_sb[r]), q_lok[NZ + r]), q_hik[NZ + r]);
        int status = 2;
        if (ND == 0) {{ /* no rate row: the moves' free block while no soft row is held */
            int s_held = 0, n_held = 0;
            for (int r = 0; r < NS; ++r) s_held = s_held || q_W[NZ + r] != 0;
            for (int i = 0; i < NZ; ++i) n_held += q_W[i] != 0;
            if (!s_held && 2 * n_held > NZ) {{
                for (int i = 0; i < NZ; ++i) {{
                    double acc = 0.0;
                    for (int j = 0; j < N; ++j) acc += Q_F[i][j] * xf[j];
                    q_qz[i] = acc;
                }}
                status = free_block();
            }}
        }}
        if (status == 2) active_set();
        for (int i = 0; i < NZ; ++i) q_w[i] = fmin(fmax(q_w[i], q_lok[i]), q_hik[i]); /* the bounds are hard */
    }}
    q_warm = 1;
    for (int i = 0; i < M; ++i) u[i] = q_w[i];
}}
"""


def _ident(name: str) -> str:
    """A C identifier from a controller name (letters, digits, `_`)."""
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out and not out[0].isdigit() else f"c_{out}"
