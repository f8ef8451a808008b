"""The one simulator-agnostic object between a host and the physics.

Built from the ego's state at the impact, it advances by one host step at a time
(``host_dt / substep`` RK4 sub-steps in the compiled kernel), returns the new pose, and keeps
the trajectory log and the recovery metrics against the reference path.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from postcrash import costs, integrate, models
from postcrash.control import ControlSpec, pack
from postcrash.control import layout as L
from postcrash.control.feedback import jacobian
from postcrash.metrics import Thresholds, as_record, recovery_metrics, verdict
from postcrash.path import ReferencePath, frenet_speed, wrap_angle
from postcrash.state import EgoState
from postcrash.vehicle import VehicleParams

DEFAULT_THRESHOLDS = Thresholds()
STATUS_OK = "ok"
STATUS_LOW_SPEED = "low_speed"  # the kinematic model took over below min_speed (DESIGN §3.5)
STATUS_DIVERGED = "diverged"  # RK4 blew up: the sub-step is too long for this vehicle
ROLLOUT_STEP_S = 0.005  # s, the longest RK4 step of an MPC's rollouts of the feedback law
_RK4_STABLE = 2.78  # RK4's stability region reaches h·|λ| = 2.785 on the negative real axis
# The columns of a run's trajectory.parquet (DESIGN §5), of ``Takeover.columns``.
TRAJECTORY_COLUMNS = ("t", "x", "y", "psi", "vx", "vy", "wz", "steer", "force",
                      "lateral_error", "heading_error")


def stable_substep(vehicle: VehicleParams, model: int, vx: float) -> float:
    """The longest RK4 sub-step stable for the vehicle's lateral modes at speed vx (from the
    eigenvalues of the model's Jacobian in vy, wz)."""
    jac = jacobian(model, vx, vehicle.as_tuple())[:, :2]  # the one feedback's gains use
    fastest = float(np.abs(np.linalg.eigvals(jac)).max())
    return _RK4_STABLE / fastest if fastest > 0.0 else math.inf


def steps_in(interval: float, substep: float, what: str) -> int:
    """How many sub-steps make ``interval``; it must be a whole number of them."""
    n = round(interval / substep)
    if n < 1 or not math.isclose(n * substep, interval, rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"{what} = {interval} s is not a whole number of {substep} s sub-steps")
    return n


def cornering_sideslip(kappa: np.ndarray, vx: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """The CG's sideslip atan(vy/vx) of steady cornering on curvature κ at speed vx, on the
    linear single-track model: β = κ·(lr − m·lf·vx² / (L·Cr)), Cr = 2·Cαr the rear axle's
    stiffness (the body points inside the curve at low speed, outside it at high)."""
    wheelbase = vehicle.lf + vehicle.lr
    return kappa * (vehicle.lr - vehicle.m * vehicle.lf * vx * vx
                    / (wheelbase * 2.0 * vehicle.c_ar))


def slide_bound(vy0: float, vehicle: VehicleParams) -> float:
    """The lateral slide no controller can beat: the impact's lateral velocity braked at most
    at the friction's μ·g, vy0² / (2·μ·g) (the paper's linear tyres know no such bound)."""
    return vy0 * vy0 / (2.0 * vehicle.friction * vehicle.g)


def diverged_message(t: float, substep: float, vx: float, vehicle: VehicleParams, model: int,
                     min_speed: float) -> str:
    """What a diverged run says: where, and the sub-step the vehicle needs there."""
    needed = stable_substep(vehicle, model, max(vx, min_speed))
    return (f"RK4 diverged at t = {t:.4g} s (vx = {vx:.3g} m/s): at substep = {substep:g} s "
            f"the vehicle's fastest lateral mode is unstable; it needs a substep below "
            f"{needed:.3g} s")


def resolve(control: ControlSpec, *, vehicle: VehicleParams, model: str, start: EgoState,
            reference: ReferencePath, duration: float, thresholds: Thresholds,
            min_speed: float, tyres: str = "linear") -> tuple[ControlSpec, object]:
    """(the controller to run, its tuning or None): "tuned" is tuned here, for the impact's
    state, on ``design_model`` where one is given (the paper's test of a law on another model),
    in the path's frame (the straight path Y = 0 from the errors at the impact)."""
    if control.kind != "tuned":
        return control, None
    from postcrash.control.tune import tune

    e_y, e_psi = reference.errors(start.x, start.y, start.psi)
    local = EgoState(start.vx, start.vy, start.wz, 0.0, float(e_y), float(e_psi))
    tuning = tune(control, vehicle=vehicle, model=control.design_model or model, start=local,
                  duration=duration, thresholds=thresholds, min_speed=min_speed, tyres=tyres)
    return tuning.spec, tuning


def planner_for(control: ControlSpec, c: np.ndarray, *, vehicle: VehicleParams, model: str,
                tyres: str, reference: ReferencePath, substep: float, min_speed: float):
    """The planner of a planned kind (control.layout.PLANNED_KINDS), or None."""
    if control.kind not in L.PLANNED_KINDS:
        return None
    from postcrash.control import mpc
    from postcrash.optimal_model import actuator_limits
    from postcrash.scenario.controller import MpcSection

    spec = control.mpc if control.mpc is not None else MpcSection().spec()
    limits = actuator_limits(vehicle, tyres, control.max_steer_rad,
                             control.max_steer_rate_rad_s, control.brakes_wheels(), min_speed)
    planner = mpc.Planner(spec, vehicle=vehicle, model=model, tyres=tyres, limits=limits,
                          reference=reference, period_s=c[L.UPDATE_STEPS] * substep,
                          vx_ref=float(c[L.VX_REF]), hold_force_n=float(c[L.F_I]))
    if spec.guide != "none":
        planner.guide = FeedbackGuide(control, c, vehicle=vehicle, model=model, tyres=tyres,
                                      reference=reference, substep=substep,
                                      min_speed=min_speed, vx0=float(c[L.VX_REF]),
                                      interval_s=planner.dt, intervals=planner.n)
    return planner


class FeedbackGuide:
    """The feedback law from a state over a plan's horizon (``mpc.guide``): the run's own
    kernel driven by ``control.kind = "feedback"`` at its default rate, as if it took over
    there. Its record (``control``) drives the periods where the planner hands over to it
    (``Planner.update``); ``rollout`` predicts it, or a plan and the law after it."""

    def __init__(self, control: ControlSpec, planned: np.ndarray, *, vehicle: VehicleParams,
                 model: str, tyres: str, reference: ReferencePath, substep: float,
                 min_speed: float, vx0: float, interval_s: float, intervals: int) -> None:
        law = dataclasses.replace(control, kind="feedback", rate_hz=ControlSpec.rate_hz,
                                  mpc=None)
        self.control, initial = pack(law, vehicle=vehicle, model=model, vx0=vx0,
                                     substep=substep, path=reference, tyres=tyres)
        # The rollouts take RK4 steps of about ROLLOUT_STEP_S, whole fractions of the law's
        # update period and of an interval: what they predict is compared, not logged.
        period = int(self.control[L.UPDATE_STEPS])
        m = steps_in(interval_s, substep, "mpc.dt_s")
        q = max(j for j in range(1, max(1, int(ROLLOUT_STEP_S / substep + 1e-9)) + 1)
                if period % j == 0 and m % j == 0)
        substep *= q
        self._coarse = q  # the run's sub-steps a rollout's step
        self._fast, _ = pack(law, vehicle=vehicle, model=model, vx0=vx0, substep=substep,
                             path=reference, tyres=tyres)
        self.planned = planned  # the planned kind's record: it holds a plan's inputs
        self._model = models.model_id(model, tyres)
        self._params = vehicle.as_array()
        self._path = reference.table()
        self._reference = reference
        self.substep = substep
        self._min_speed = min_speed
        self._m = steps_in(interval_s, substep, "mpc.dt_s")
        self._first = min(int(self._fast[L.UPDATE_STEPS]), self._m)
        self._n = intervals
        self._held = np.array([L.B_FL, L.B_FR, L.B_RL, L.B_RR, L.F_U]
                              if control.brakes_wheels() else [L.F_U], dtype=np.int64)
        self._log = integrate.new_log(1)
        self._max_steer = float(self.control[L.MAX_STEER])
        # Load (or, on a cold cache, compile) the rollouts' kernels, the law's and the planned
        # kind's, now, not in the first update, whose planning time is measured
        # (mpc_solve_ms_p99 read 17 s on a cold cache).
        still = np.array([vx0, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.rollout(0, still, initial, 0.0, None, 0.0, 0)
        self.rollout(0, still, initial, 0.0, np.zeros((intervals, len(self._held) + 1)), 0.0, 0)

    def rollout(self, k: int, state: np.ndarray, cs: np.ndarray, steer: float,
                plan: np.ndarray | None, rate_reach: float,
                tail: int) -> tuple[np.ndarray, np.ndarray]:
        """(the law's inputs over the first N intervals, (N, n_u): δ', then B_fl … B_rr with
        wheel brakes, then F, in N; the states x_0 … x_N+tail (e_y, e_ψ unwrapped from x_0's,
        vx, vy, wz, δ)) from ``state`` at global sub-step k, the running state ``cs`` with
        ``steer`` now: the law drives all of it, or, given a ``plan`` (N, n_u, the same
        units), the plan's inputs held interval by interval as the kernel holds a planned
        kind's, then the law for the ``tail`` intervals after it."""
        n, h, m = self._n, self.substep, self._m
        if plan is not None and len(plan) != n:
            raise ValueError(f"a plan of {len(plan)} intervals, expected {n}")
        done, at_first, at_end, states = self._predict(k, state, cs, steer, plan, rate_reach,
                                                       n + tail, h, m, self._fast)
        ends = (k + m * np.arange(1, n + tail + 1)) * h
        steers = np.concatenate([[steer], np.clip(
            at_end[:, L.D_U] + at_end[:, L.RATE] * (ends - at_end[:, L.T_U]),
            -self._max_steer, self._max_steer)])
        out = np.zeros((n, len(self._held) + 1))
        if plan is None:
            out[:, 0] = np.diff(steers[:n + 1]) / (m * h)
            out[:, 1:] = 0.5 * (at_first[:n][:, self._held] + at_end[:n][:, self._held])
        pose = np.vstack([state, states])
        e_y, e_psi, _ = self._reference.along(pose[:, 3], pose[:, 4], pose[:, 5])
        e_psi = np.unwrap(e_psi)
        frenet = np.column_stack([e_y, e_psi - e_psi[0] + wrap_angle(e_psi[0]),
                                  pose[:, 0], pose[:, 1], pose[:, 2], steers])
        return out, frenet

    def peak(self, k: int, state: np.ndarray, cs: np.ndarray, steer: float,
             plan: np.ndarray | None, rate_reach: float, intervals: int,
             exact: bool) -> float:
        """The largest |e_y| of a prediction of ``intervals`` intervals from ``state`` at
        global sub-step k: ``plan``'s rows (any number, the units of ``rollout``'s; None:
        none) held, then the law; at the rollouts' coarser step, or (``exact``) at the run's
        own sub-step, as the run would drive it. Infinite where RK4 diverged."""
        h, m, law = self.substep, self._m, self._fast
        plan = plan if plan is not None else np.zeros((0, len(self._held) + 1))
        if exact:
            h, m, law, k = h / self._coarse, m * self._coarse, self.control, k * self._coarse
        done, _, _, states = self._predict(k, state, cs, steer, plan, rate_reach, intervals,
                                           h, m, law)
        if done < intervals:
            return math.inf
        e_y, _, _ = self._reference.along(states[:, 3], states[:, 4], states[:, 5])
        return float(np.max(np.abs(e_y)))

    def _predict(self, k, state, cs, steer, plan, rate_reach, total, h, m, law):
        """(intervals done, the running state at each interval's first step and at its end,
        the states at the ends): ``plan``'s rows held, then the law (record ``law``) to
        ``total`` intervals of m steps of h; after a divergence the states stay where they
        were."""
        x = state.copy()
        cs = cs.copy()
        cs[L.D_U], cs[L.T_U], cs[L.RATE] = steer, k * h, 0.0
        at_first = np.zeros((total, L.N_CSTATE))
        at_end = np.zeros((total, L.N_CSTATE))
        states = np.zeros((total, 6))
        no_plan = np.zeros((0, len(self._held) + 1))
        p = 0 if plan is None else min(len(plan), total)
        done = 0
        if p:
            cs[L.NEXT_K] = 1 << 62
            done = integrate.run_intervals(
                x, k, p, m, 0, h, self._model, self._params, self.planned, cs, self._path,
                self._min_speed, plan, self._held, rate_reach, self._max_steer, self._log,
                at_first, at_end, states)
        if done == p and p < total:
            cs[L.NEXT_K] = k + p * m  # the law takes over from the plan's end
            first = self._first if p == 0 else 0
            done += integrate.run_intervals(
                x, k + p * m, total - p, m, first, h, self._model, self._params, law, cs,
                self._path, self._min_speed, no_plan, self._held, 0.0, self._max_steer,
                self._log, at_first[p:], at_end[p:], states[p:])
        if done < total:  # RK4 diverged: the prediction stays where it was
            states[done:] = states[done - 1] if done else state
            at_end[done:] = at_end[done - 1] if done else cs
        return done, at_first, at_end, states


class Takeover:
    def __init__(self, *, vehicle: VehicleParams, model: str, control: ControlSpec,
                 start: EgoState, substep: float, log_interval: float, duration: float,
                 reference: ReferencePath, thresholds: Thresholds = DEFAULT_THRESHOLDS,
                 min_speed: float = 1.0, tyres: str = "linear") -> None:
        """``control`` is the controller ("tuned" is tuned here, for ``start``); ``tyres``:
        "linear" (the paper's models), "fiala" or "pacejka" (DESIGN §3.6)."""
        control, self.tuning = resolve(control, vehicle=vehicle, model=model, start=start,
                                       reference=reference, duration=duration,
                                       thresholds=thresholds, min_speed=min_speed,
                                       tyres=tyres)
        self.control = control
        self.vehicle = vehicle
        self._model = models.model_id(model, tyres)
        self._params = vehicle.as_array()
        self._control, self._cstate = pack(control, vehicle=vehicle, model=model, vx0=start.vx,
                                           substep=substep, path=reference, tyres=tyres)
        self._path = reference.table()
        self.start = start
        self._state = start.as_array()
        self._h = substep
        self._steps_per_log = steps_in(log_interval, substep, "log_interval")
        self._min_speed = min_speed
        self._reference = reference
        self._thresholds = thresholds
        self.duration = duration
        self._k = 0
        self._first_kinematic = -1
        self._diverged = -1
        self._last_kick = -1
        self.message: str | None = None
        self._log = integrate.new_log(round(duration / log_interval) + 1)
        # A planned kind's updates (control.layout.PLANNED_KINDS) are its planner's.
        self.planner = planner_for(control, self._control, vehicle=vehicle, model=model,
                                   tyres=tyres, reference=reference, substep=substep,
                                   min_speed=min_speed)
        self._next_plan = 0
        self._driver = self._control  # the record the kernel runs: a planner may hand over
        if self.planner is not None:
            self._plan_at(0)
        integrate.log_state(self._state, 0, self._h, self._model, self._params, self._driver,
                            self._cstate, self._path, self._min_speed, self._log, 0)
        self._rows = 1

    @property
    def t(self) -> float:
        """Seconds since the impact."""
        return self._k * self._h

    @property
    def finished(self) -> bool:
        """The recovery duration is over."""
        return self.t >= self.duration - 0.5 * self._h

    @property
    def state(self) -> EgoState:
        return EgoState(*self._state.tolist())

    def set_input(self, steer_rad: float, extra_force_n: float) -> None:
        """The inputs for the next host steps of an "external" law: steering, and tractive
        force on top of F_i."""
        self._cstate[L.STEER_IN] = steer_rad
        self._cstate[L.FORCE_IN] = extra_force_n

    @property
    def initial_force_n(self) -> float:
        return float(self._control[L.F_I])

    def advance(self, host_dt: float) -> EgoState:
        """Integrate one host step and return the state at its end."""
        return self.advance_steps(steps_in(host_dt, self._h, "the host step"))

    @property
    def substep(self) -> float:
        return self._h

    @property
    def thresholds(self) -> Thresholds:
        return self._thresholds

    @property
    def reference(self) -> ReferencePath:
        return self._reference

    def advance_steps(self, n: int) -> EgoState:
        """Integrate n sub-steps and return the state at their end (``advance`` by steps:
        the same kernel, so any split of a stretch gives the same states bit for bit). A
        planned kind's stretch is cut at its updates, each made by its planner from the state
        there."""
        if self.planner is None:
            return self._integrate(n)
        while n > 0 and self._diverged < 0:
            if self._k >= self._next_plan:
                self._plan_at(self._k)
            m = min(n, self._next_plan - self._k)
            self._integrate(m)
            n -= m
        if n > 0:
            self._integrate(n)
        return self.state

    def _plan_at(self, k: int) -> None:
        """The planner's update at global sub-step k; the next one an update period on. Until
        then the kernel holds the plan's input (its own schedule, ``NEXT_K``, is moved past
        it), or, where the planner hands this period over to the feedback law, runs that law
        from its record (``FeedbackGuide``), updating from now on at its own rate."""
        handed = self.planner.update(k * self._h, self._state, self._cstate)
        self._next_plan = k + int(self._control[L.UPDATE_STEPS])
        self._driver = self.planner.guide.control if handed else self._control
        self._cstate[L.NEXT_K] = k if handed else self._next_plan

    def _integrate(self, n: int) -> EgoState:
        if self._diverged >= 0:
            self._k += n  # the run ended at the divergence: the vehicle stays where it was
            return self.state
        self._grow_log(self._rows + n // self._steps_per_log + 1)
        clock = costs.active
        start = time.perf_counter() if clock is not None else 0.0
        self._rows, first_kinematic, diverged = integrate.run_steps(
            self._state, self._k, n, self._h, self._model, self._params, self._driver,
            self._cstate, self._path, self._min_speed, self._steps_per_log, self._log, self._rows)
        if clock is not None:
            clock.kernel_s += time.perf_counter() - start
        if self._first_kinematic < 0 and first_kinematic >= 0:
            self._first_kinematic = first_kinematic
        if diverged >= 0:
            self._diverged = diverged
            self.message = diverged_message(diverged * self._h, self._h, float(self._state[0]),
                                            self.vehicle, self._model, self._min_speed)
        self._k += n
        return self.state

    def save(self) -> tuple:
        """Everything ``advance`` changes, for ``restore``: a contact search goes back to the
        start of a stretch it has integrated (DESIGN §3.9)."""
        return (self._state.copy(), self._cstate.copy(), self._k, self._rows,
                self._first_kinematic, self._diverged, self._last_kick, self.message,
                None if self.planner is None else (self.planner.save(), self._next_plan,
                                                   self._driver))

    def restore(self, saved: tuple) -> None:
        state, cstate, self._k, self._rows, self._first_kinematic, self._diverged, \
            self._last_kick, self.message, planned = saved
        self._state[:] = state
        self._cstate[:] = cstate
        if self.planner is not None:
            self.planner.restore(planned[0])
            self._next_plan, self._driver = planned[1], planned[2]

    def kick(self, vx: float, vy: float, wz: float) -> None:
        """An impulse: the body velocities and the yaw rate jump to these (body frame); the
        pose stays. The log's row at this instant, if it has one, keeps the state before."""
        self._state[0], self._state[1], self._state[2] = vx, vy, wz
        if self.t <= self.duration + 0.5 * self._h:  # the last within the recovery's window
            self._last_kick = self._k

    def _grow_log(self, rows: int) -> None:
        if rows > len(self._log):
            grown = integrate.new_log(max(rows, 2 * len(self._log)))
            grown[: self._rows] = self._log[: self._rows]
            self._log = grown

    @property
    def diverged(self) -> bool:
        return self._diverged >= 0

    @property
    def status(self) -> str:
        if self._diverged >= 0:
            return STATUS_DIVERGED
        return STATUS_LOW_SPEED if self._first_kinematic >= 0 else STATUS_OK

    @property
    def kinematic_from_s(self) -> float | None:
        return None if self._first_kinematic < 0 else self._first_kinematic * self._h

    def trajectory(self) -> dict[str, np.ndarray]:
        """The log, one row per log_interval from t = 0 (DESIGN §5 columns)."""
        return self._logged()[0]

    def columns(self) -> dict[str, np.ndarray]:
        """The log as ``trajectory.parquet`` has it: TRAJECTORY_COLUMNS."""
        trajectory = self.trajectory()
        return {name: trajectory[name] for name in TRAJECTORY_COLUMNS}

    def _logged(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The trajectory, and the station of each row along the path: the errors are where
        the run is on its path, followed row by row as the kernels follow it."""
        log = self._log[: self._rows]
        columns = {name: log[:, i].copy() for i, name in enumerate(integrate.LOG_NAMES)}
        columns["lateral_error"], columns["heading_error"], station = self._reference.along(
            columns["x"], columns["y"], columns["psi"])
        return columns, station

    def metrics(self) -> dict[str, object]:
        """The recovery metrics over its window, t in [0, duration] (a host may drive the
        vehicle on past it: a wreck rolling to rest; its trajectory has those rows)."""
        tr, station = self._logged()
        tr["station"] = station
        inside = tr["t"] <= self.duration + 0.5 * self._h
        if not inside.all():
            tr = {name: column[inside] for name, column in tr.items()}
        e_wz = tr["wz"]
        if self._reference.curvature.any():
            # On a curve a car on its path is not parallel to it: its CG slips at the steady
            # cornering sideslip β. Its attitude is the path's direction less β, and it turns at
            # the path's rate less β's own (β follows κ in and out of a bend: 0.06 rad/s at
            # 10 m/s into the racetrack's 20 m arcs, over the 0.05 threshold on a car 3 cm
            # from its path). On a straight path both are the path's, bit for bit.
            kappa = self._reference.curvature_along(tr["station"])
            e_wz = e_wz - kappa * frenet_speed(kappa, tr["lateral_error"], tr["heading_error"],
                                               tr["vx"], tr["vy"])
            sideslip = cornering_sideslip(kappa, tr["vx"], self.vehicle)
            tr["heading_error"] = wrap_angle(tr["heading_error"] + sideslip)
            if len(tr["t"]) > 1:
                e_wz = e_wz + np.gradient(sideslip, tr["t"])
        record = as_record(recovery_metrics(
            tr["t"], tr["vx"], tr["vy"], tr["wz"], tr["steer"], tr["force"],
            tr["lateral_error"], tr["heading_error"], self._thresholds, e_wz,
            tr["lateral_accel"], tr["tyre_use"], tr["sliding"]))
        last_impact = self._last_kick * self._h if 0 < self._last_kick else None
        record["recovered"], record["recovered_reason"] = verdict(
            record["recovered"], record["held_s"], self.duration, self._thresholds,
            (tr["lateral_error"][-1], tr["heading_error"][-1], e_wz[-1]), last_impact)
        record["status"] = self.status
        record["kinematic_from_s"] = self.kinematic_from_s
        record["lateral_slide_bound_m"] = slide_bound(self.start.vy, self.vehicle)
        if self.planner is not None:
            record.update(self.planner.metrics())
        if self.diverged:
            record["recovered"], record["time_to_recovery_s"] = False, None
            record["recovered_reason"] = "diverged"
            record["message"] = self.message
        return record
