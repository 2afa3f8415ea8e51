"""The compiled loop kernel against python-control, scipy and a plain numpy loop, on the same closed loop.

One process, one closed loop (the paper's LQG on the continuous-road truth,
60 s at 1 ms), the same inputs: ridelab's kernel (`simulate`), python-control's
`forced_response` and `scipy.signal.dlsim` on the exact discrete loop
(`ridelab.control.analysis.loop_system`, driven by the road samples, the road's
increments and the sensor noise), and a plain numpy time loop over the same
matrices. Checks that all four agree to 1e-9 and prints steps/s and ratios
beside issue 8's targets (the machine is shared and noisy: read the ratios).
Run: ``python benchmarks/bench_kernel.py``.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.signal as ss
from _timing import best_of

from ridelab.control.analysis import loop_system
from ridelab.control.scenario import design
from ridelab.models.halfcar import RMS_SIGNALS
from ridelab.scenario.files import builtin
from ridelab.simulation.arrays import linear_kernel_plant, sensor_noise, static_state, step_increments
from ridelab.simulation.draws import unit_noise, wheel_road
from ridelab.simulation.loop import run_controller, simulate

TARGET_VS_CONTROL = 20.0


def main() -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # as the command line runs ridelab (ridelab.single_blas_thread): one BLAS thread
    d = design(builtin())
    ctrl = d.controllers["lqg"]
    dt = d.dt
    road = wheel_road(d, np.random.default_rng(1))
    n = road.t.size
    noise = unit_noise(np.random.default_rng(2), n, sensors=d.vehicle.sensors)
    loop = loop_system(d.truth, ctrl, dt, RMS_SIGNALS)
    e = step_increments(d.truth, road, dt)
    v = sensor_noise(ctrl, noise, n)
    U = np.hstack([road.r, e, v])  # (n, 2 + ns + m)
    B = np.hstack([loop.Bq, loop.Be, loop.Bv])
    D = np.hstack([loop.Dq, np.zeros((loop.C.shape[0], loop.Be.shape[1])), loop.Dv])
    x0 = np.zeros(loop.A.shape[0])
    x0[: d.truth.A.shape[0]] = static_state(d.truth, road.r[0])

    simulate(d.truth, road, dt, [ctrl], noise, RMS_SIGNALS)  # compile / load the kernel first
    ours = simulate(d.truth, road, dt, [ctrl], noise, RMS_SIGNALS)["lqg"]
    Y_ours = np.column_stack([ours.signals[s] for s in RMS_SIGNALS])

    sys_c = control.ss(loop.A, B, loop.C, D, dt)
    T = np.arange(n) * dt
    Y_ctrl = control.forced_response(sys_c, T, U.T, X0=x0).outputs.T
    Y_dlsim = ss.dlsim(ss.dlti(loop.A, B, loop.C, D, dt=dt), U, x0=x0)[1]

    def numpy_loop() -> np.ndarray:
        x = x0.copy()
        Y = np.empty((n, loop.C.shape[0]))
        A, C = loop.A, loop.C
        for k in range(n):
            Y[k] = C @ x + D @ U[k]
            x = A @ x + B @ U[k]
        return Y

    Y_np = numpy_loop()
    scale = np.abs(Y_ours).max(axis=0)
    for name, Y in (("control.forced_response", Y_ctrl), ("scipy.signal.dlsim", Y_dlsim), ("numpy loop", Y_np)):
        err = float((np.abs(Y - Y_ours).max(axis=0) / scale).max())
        print(f"agreement with {name:<26} max relative difference {err:.1e}  {'ok' if err < 1e-9 else 'FAIL'}")

    t_ours = best_of(lambda: simulate(d.truth, road, dt, [ctrl], noise, RMS_SIGNALS), n=9)
    kp = linear_kernel_plant(d.truth, road, dt)
    t_kernel = best_of(lambda: run_controller(kp, ctrl, noise, None, 0), n=9)
    t_ctrl = best_of(lambda: control.forced_response(sys_c, T, U.T, X0=x0))
    t_dlsim = best_of(lambda: ss.dlsim(ss.dlti(loop.A, B, loop.C, D, dt=dt), U, x0=x0))
    t_np = best_of(numpy_loop, n=1)
    print(f"\nLQG loop, {n} steps of {dt * 1e3:g} ms, one realisation")
    print(f"{'what':<28}{'steps/s':>14}{'vs control':>12}")
    for name, t in (
        ("ridelab simulate()", t_ours),
        ("ridelab kernel call alone", t_kernel),
        ("control.forced_response", t_ctrl),
        ("scipy.signal.dlsim", t_dlsim),
        ("numpy loop", t_np),
    ):
        print(f"{name:<28}{n / t:>14.3g}{t_ctrl / t:>12.2f}")
    for what, t in (("simulate()", t_ours), ("kernel call", t_kernel)):
        ratio = t_ctrl / t
        verdict = "met" if ratio >= TARGET_VS_CONTROL else "NOT met"
        print(f"target: one realisation >= {TARGET_VS_CONTROL:g}x python-control, {what}: {ratio:.1f}x — {verdict}")
    print("(simulate() includes building the loop inputs: exact step matrices, road increments, sensor rows, outputs)")

    # end to end (issue 16): what a user pays per simulated step of an lqg-only scenario (passive is simulated as its
    # reference), road drawing, sensor noise, outputs and metrics included: pipeline.run at 120 s minus at 5 s over
    # the extra steps, beside python-control's forced_response per step on the LQG loop with its inputs given
    from ridelab.pipeline import run
    from ridelab.scenario.files import parse_scenario

    def scenario(seconds: float):  # type: ignore[no-untyped-def]
        return parse_scenario({"simulation": {"duration": seconds, "discard": 1.0, "controllers": ["passive", "lqg"]},
                               "validation": {"enabled": False}})  # fmt: skip

    short, long = scenario(5.0), scenario(120.0)
    run(short)
    t_short, t_long = best_of(lambda: run(short), n=3), best_of(lambda: run(long), n=3)
    per_step = (t_long - t_short) / round(115.0 / dt)
    ctrl_step = t_ctrl / n
    e2e = ctrl_step / per_step
    print(f"end to end, pipeline.run per simulated step: {per_step * 1e6:.2f} us vs control.forced_response "
          f"{ctrl_step * 1e6:.2f} us: {e2e:.1f}x (kernel call alone {t_ctrl / t_kernel:.1f}x) — target >= "
          f"{TARGET_VS_CONTROL:g}x: {'met' if e2e >= TARGET_VS_CONTROL else 'NOT met'}")  # fmt: skip

    # batched realisations (the Monte Carlo path): one thread per core, the kernel releases the GIL
    from ridelab.simulation.loop import linear_batch
    from ridelab.simulation.validation import _sqrtm_psd

    R, nb = 64, 10_000
    kf = ctrl.kalman
    assert kf is not None and ctrl.K is not None
    rng = np.random.default_rng(3)
    Ad, Bd, Qd = kf.model.Ad, kf.model.Bd, kf.model.Qd
    nx, m = Ad.shape[0], kf.Cy.shape[0]
    # drawn in the kernel's layout, batch axis last: (steps, states, realisations)
    Fq = _sqrtm_psd(Qd)
    e = np.einsum("ij,kjb->kib", Fq, rng.standard_normal((nb, Fq.shape[1], R)))
    v_b = rng.standard_normal((nb, m, R)) * np.sqrt(np.diag(kf.Rv))[:, None]

    def batch() -> None:
        linear_batch(Ad, Bd, np.zeros((nx, R)), e, ctrl.K, kf.Cy, kf.Dy, v_b, kf, np.zeros((nx, R)))

    reused = (np.empty((nb, nx, R)), np.empty((nb, nx, R)), np.empty((nb, m, R)))  # (truth = the design model)

    def batch_into() -> None:  # the same, into arrays the caller keeps between batches (no first touch of memory)
        linear_batch(Ad, Bd, np.zeros((nx, R)), e, ctrl.K, kf.Cy, kf.Dy, v_b, kf, np.zeros((nx, R)), out=reused)

    batch()
    batch_into()
    t_b, t_bi = best_of(batch), best_of(batch_into)
    rate_b, rate_bi = R * nb / t_b, R * nb / t_bi
    print(f"\nbatched LQG ({R} realisations x {nb} steps): {rate_b:.3g} realisation-steps/s with new output arrays, "
          f"{rate_bi:.3g} into reused ones — target >= 1e7: {'met' if rate_bi >= 1e7 else 'NOT met'} (reused), "
          f"{'met' if rate_b >= 1e7 else 'NOT met'} (new)")  # fmt: skip

    # the nonlinear plant with faults: limits, lift-off, 1 % spikes on every sensor, gating
    from ridelab.models.halfcar import ROADS, SENSORS
    from ridelab.models.nonlinear import nonlinear_plant
    from ridelab.roads.continuous import continuous_wheel_inputs
    from ridelab.simulation.arrays import nonlinear_kernel_plant
    from ridelab.simulation.faults import FaultSpec, draw_faults

    v = d.system
    road4 = continuous_wheel_inputs(d.road, d.speed, d.params.wheelbase, dt, n, v.A, v.B[:, v.input_index(ROADS)],
                                    np.random.default_rng(1), 4)  # fmt: skip
    plant = nonlinear_plant(d.vehicle, dt, force_limit=8000.0, actuator_bandwidth_hz=20.0, travel_limit=0.1)
    kp4 = nonlinear_kernel_plant(plant, road4, dt)
    seeds = dict(zip(SENSORS, np.random.SeedSequence(5).spawn(len(SENSORS)), strict=True))
    faults = draw_faults({s: FaultSpec(spike_rate=0.01) for s in kf.sensors}, kf.sensors, kf.noise_std, dt, n, seeds)
    run_controller(kp4, ctrl, noise, faults, 0, gate=15.1)
    t_nl = best_of(lambda: run_controller(kp4, ctrl, noise, faults, 0, gate=15.1))
    rate_nl = n / t_nl
    share = plant.nl_forces(run_controller(kp4, ctrl, noise, faults, 0, gate=15.1)[0], road4.r).any(axis=1).mean()
    print(f"\nnonlinear plant (limits, lift-off: a nonlinear force in {100 * share:.0f} % of the steps) + 1 % spikes on "
          f"every sensor, gated")  # fmt: skip
    print(f"  one realisation (kernel call): {rate_nl:.3g} steps/s")
    # the same, batched (the Monte Carlo path): each realisation its own noise and faults, filter mode and recursion
    from ridelab.simulation.arrays import ESTIMATED, controller_arrays, stack_realisations
    from ridelab.simulation.loop import run_arrays

    R_nl, n_nl, parts = 64, 10_000, []
    road_nl = continuous_wheel_inputs(d.road, d.speed, d.params.wheelbase, dt, n_nl, v.A, v.B[:, v.input_index(ROADS)],
                                      np.random.default_rng(8), 4)  # fmt: skip
    kp_nl = nonlinear_kernel_plant(plant, road_nl, dt)
    for i in range(R_nl):
        seeds_i = dict(zip(SENSORS, np.random.SeedSequence(50 + i).spawn(len(SENSORS)), strict=True))
        faults_i = draw_faults({s: FaultSpec(spike_rate=0.01) for s in kf.sensors}, kf.sensors, kf.noise_std, dt, n_nl,
                               seeds_i)  # fmt: skip
        noise_i = unit_noise(np.random.default_rng(60 + i), n_nl, sensors=d.vehicle.sensors)
        parts.append((kp_nl.inputs, controller_arrays(kp_nl, ctrl, noise_i, faults_i, 0, gate=15.1)))
    inputs_nl, arrays_nl = stack_realisations(parts)

    def batch_nl() -> None:
        run_arrays(ESTIMATED, kp_nl.arrays, inputs_nl, arrays_nl, innovations=False)

    batch_nl()
    rate_bnl = R_nl * n_nl / best_of(batch_nl)
    print(f"  batched, {R_nl} realisations x {n_nl} steps on the cores: {rate_bnl:.3g} realisation-steps/s")
    print(f"target: nonlinear plant + faults >= 1e6 steps/s: batched {rate_bnl:.3g} — "
          f"{'met' if rate_bnl >= 1e6 else 'NOT met'}; one realisation {rate_nl:.3g} — "
          f"{'met' if rate_nl >= 1e6 else 'NOT met'}")  # fmt: skip


if __name__ == "__main__":
    main()
