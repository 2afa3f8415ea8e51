"""Deployable controllers: a designed estimating controller as data (JSON, MATLAB .mat) and as dependency-free C99.

The timing contract (SPEC 5, the compiled kernel's, :func:`ridelab.kernel.plant_loop`), at every sample ``t_k``::

    sample   y[k] (NaN: a missing sample)
    update   nu = y - Cy x(k|k-1) - Dy u[k-1];  rows used: finite, and nu_j^2 <= gate S_jj (gating);
             all used and the filter steady: x(k|k) = x(k|k-1) + L nu (the steady gain);
             else its own covariance recursion: the used rows one scalar row after the other in Joseph form
             (from P(k|k-1) = P_ss when it leaves the steady state), without partial updates none when a row is missing
    compute  u[k] = clip(-K x(k|k), +-force_limit)
    hold     u[k] over [t_k, t_k + dt)
    predict  x(k+1|k) = Ad x(k|k) + Bd u[k];  P(k+1|k) = Ad P(k|k) Ad' + Qd, back to the steady gain when within
             1e-9 max|P_ss| of P_ss

The C code (:func:`c_source`) does exactly this with fixed-size arrays (no allocation, no library but libm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.controllers import ControllerDesign
from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.models.vehicle import signal_unit

#: Export formats of ``ridelab export``.
FORMATS = ("json", "mat", "c")


@dataclass(frozen=True)
class ExportedController:
    """A discrete estimating controller, all a target needs to run it.

    Parameters
    ----------
    name, kind : str
    dt : float — sample period [s]
    Ad : (n, n); Bd : (n, m) — the filter's discrete design model (forces held)
    Cy : (p, n); Dy : (p, m) — its sensor rows and force feed-through
    L : (n, p) — the steady filter gain; K : (m, n) — the state-feedback gain [N per state unit]
    Qd : (n, n); Rv : (p,) — process and sensor noise (diagonal) per sample; P_ss : (n, n) — steady ``P(k|k-1)``;
    P0 : (n, n) — the prior ``P(0|-1)`` (``P_ss``: steady from the start)
    states, sensors, forces : tuple of str; sensor_units : tuple of str
    gate : float — innovation gate on ``nu_j^2 / S_jj`` (inf: none); partial : bool — update with the rows present
    force_limit : float — [N] (inf: none)
    """

    name: str
    kind: str
    dt: float
    Ad: Array
    Bd: Array
    Cy: Array
    Dy: Array
    L: Array
    K: Array
    Qd: Array
    Rv: Array
    P_ss: Array
    P0: Array
    states: tuple[str, ...]
    sensors: tuple[str, ...]
    forces: tuple[str, ...]
    sensor_units: tuple[str, ...]
    gate: float
    partial: bool
    force_limit: float

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (matrices as nested lists; an infinite gate or limit as ``null`` with a flag)."""
        out: dict[str, Any] = {
            "name": self.name, "kind": self.kind, "dt_s": self.dt, "states": list(self.states),
            "sensors": list(self.sensors), "sensor_units": list(self.sensor_units), "forces": list(self.forces),
            "force_unit": "N", "timing": TIMING,
            **{k: np.asarray(getattr(self, k)).tolist() for k in ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "Rv", "P_ss",
                                                                    "P0")},
            "gate": self.gate, "partial_updates": self.partial, "force_limit_N": self.force_limit,
        }  # fmt: skip
        return out


#: The timing contract, as written into every export.
TIMING = (
    "at t_k: sample y[k]; update x(k|k) with the innovation y - Cy x(k|k-1) - Dy u[k-1] (rows not finite or outside "
    "the gate left out; steady gain L when every row is used and the filter is steady, else the covariance recursion "
    "in Joseph form); u[k] = clip(-K x(k|k)); hold u[k] over [t_k, t_k + dt); x(k+1|k) = Ad x(k|k) + Bd u[k]"
)


def exported(ctrl: ControllerDesign, dt: float, gate: float, partial: bool, force_limit: float) -> ExportedController:
    """The deployable form of an estimating controller (``feedback == "estimate"``).

    Raises
    ------
    ScenarioError
        For a controller without a filter (nothing to deploy on sensors: its law needs the true state).
    """
    kf = ctrl.kalman
    if ctrl.feedback != "estimate" or kf is None or ctrl.K is None:
        raise ScenarioError("--controller", ctrl.name, "an estimating controller (kind lqg, dlqg or preview_lqg): "
                            "the others feed back the true state")  # fmt: skip
    P0 = kf.P_pred if ctrl.schedule is None else ctrl.schedule.P_pred[0]
    return ExportedController(
        name=ctrl.name, kind=ctrl.kind, dt=dt, Ad=kf.model.Ad, Bd=kf.model.Bd, Cy=kf.Cy, Dy=kf.Dy, L=kf.L, K=ctrl.K,
        Qd=kf.model.Qd, Rv=np.diag(kf.Rv).copy(), P_ss=kf.P_pred, P0=P0, states=tuple(kf.model.states),
        sensors=tuple(kf.sensors), forces=tuple(kf.model.inputs), sensor_units=tuple(signal_unit(s) for s in kf.sensors),
        gate=float(gate), partial=bool(partial), force_limit=float(force_limit),
    )  # fmt: skip


def write_mat(e: ExportedController, path: str) -> None:
    """A MATLAB ``.mat`` file (``scipy.io.savemat``): every matrix by its name, the names as cell arrays."""
    import scipy.io

    data: dict[str, Any] = {k: np.atleast_2d(np.asarray(getattr(e, k), dtype=float)) for k in
                            ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "P_ss", "P0")}  # fmt: skip
    data["Rv"] = np.asarray(e.Rv, dtype=float)[:, None]
    data.update({"dt": e.dt, "gate": e.gate, "partial_updates": float(e.partial), "force_limit": e.force_limit,
                 "states": np.array(e.states, dtype=object), "sensors": np.array(e.sensors, dtype=object),
                 "forces": np.array(e.forces, dtype=object), "timing": TIMING, "name": e.name})  # fmt: skip
    scipy.io.savemat(path, data)


def _c_array(name: str, a: Array) -> str:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    rows = ",\n    ".join("{" + ", ".join(repr(float(x)) if np.isfinite(x) else "0.0" for x in row) + "}" for row in a)
    return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n    {rows}\n}};\n"


def _c_num(x: float) -> str:
    return "INFINITY" if np.isinf(x) else repr(float(x))


def c_source(e: ExportedController) -> tuple[str, str]:
    """``ridelab_<name>.h`` and ``ridelab_<name>.c``: C99, fixed-size arrays, ``<name>_init`` and
    ``<name>_step(const double y[], double u[])`` (the timing contract of the module doc)."""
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
    arrays = "".join(_c_array(k, getattr(e, k)) for k in ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "P_ss", "P0"))
    arrays += _c_array("Rv", np.asarray(e.Rv)[None, :])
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

static double abs_max(const double A[N][N]) {{
    double v = 0.0;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j)
            if (fabs(A[i][j]) > v) v = fabs(A[i][j]);
    return v;
}}

void {c}_init(void) {{
    memset(xp, 0, sizeof xp);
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
    for (int i = 0; i < M; ++i) {{ /* u = clip(-K xf) */
        double acc = 0.0;
        for (int q = 0; q < N; ++q) acc -= K[i][q] * xf[q];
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


def _ident(name: str) -> str:
    """A C identifier from a controller name (letters, digits, ``_``)."""
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out and not out[0].isdigit() else f"c_{out}"


def controller_export(d: Any, name: str) -> ExportedController:
    """The deployable form of the scenario's controller ``name`` (its gate, partial updates and force limit from
    the scenario). ``d``: a :class:`ridelab.pipeline.Design`."""
    if name not in d.controllers:
        raise ScenarioError("--controller", name, f"a controller of the scenario: {', '.join(d.controllers)}")
    sc = d.scenario
    kal = sc.kalman_for(name)
    limit = sc.plant.force_limit if sc.plant.model == "nonlinear" and sc.plant.force_limit is not None else float("inf")
    return exported(d.controllers[name], d.dt, kal.gate(), kal.partial_updates, limit)


def write_export(e: ExportedController, fmt: str, folder: Any) -> list[Any]:
    """Write ``e`` in ``fmt`` (:data:`FORMATS`) into ``folder``; returns the paths written."""
    import json
    from pathlib import Path

    from ridelab.metrics import strict_json

    out = Path(folder)
    c = _ident(e.name)
    if fmt == "json":
        path = out / f"ridelab_{c}.json"
        path.write_text(json.dumps(strict_json(e.as_dict()), indent=1, allow_nan=False) + "\n", encoding="utf-8")
        return [path]
    if fmt == "mat":
        path = out / f"ridelab_{c}.mat"
        write_mat(e, str(path))
        return [path]
    if fmt == "c":
        header, source = c_source(e)
        h, s = out / f"ridelab_{c}.h", out / f"ridelab_{c}.c"
        h.write_text(header, encoding="utf-8")
        s.write_text(source, encoding="utf-8")
        return [h, s]
    raise ScenarioError("--format", fmt, f"one of {', '.join(FORMATS)}")
