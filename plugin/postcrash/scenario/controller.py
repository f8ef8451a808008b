"""`[control]`: the recovery controller (DESIGN §3.8), its kind and the paper's law's fields;
also what drives a striker vehicle or a vehicle struck later."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from postcrash import control
from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.scenario.base import NonNegative, Positive, Section, names

TUNE_START = "paper-case2-generalized"  # tuned's starting point without a preset
_LAW_FIELDS = ("k_dir", "a1_deg", "k1", "tau0", "tau1", "tau2", "tau3", "a_c", "tau_c1", "tau_c2")


class MpcSection(Section):
    """`[control.mpc]`: the model-predictive controller's horizon, weights and budget (DESIGN
    §3.12)."""

    horizon_s: Positive = Field(2.5, description="[s] The plan's horizon.")
    dt_s: Positive | None = Field(
        0.1, description=(
            "[s] An interval of the plan (a whole number of update periods); none: the update "
            "period, 1 / `rate_hz`."))
    peak_weight: NonNegative = Field(
        1000.0, description="[1/m] The cost of the peak |e_y| over the past and the horizon.")
    lateral_weight: NonNegative = Field(
        4.0, description="[1/(m²·s)] The cost of e_y², per second of the horizon.")
    heading_weight: NonNegative = Field(
        40.0, description="[1/(rad²·s)] The cost of e_ψ², per second.")
    yaw_rate_weight: NonNegative = Field(
        4.0, description="[s/rad²] The cost of wz², per second.")
    speed_weight: NonNegative = Field(
        0.0, description="[s/m²] The cost of the speed off the impact's, squared, per second.")
    input_weight: NonNegative = Field(
        1.0, description="[1/s] The cost of each input's square over its limit's, per second.")
    terminal_factor: NonNegative = Field(
        10.0, description="[s] The horizon's last state weighs this many seconds more.")
    iterations: Annotated[int, Field(ge=1)] = Field(
        4, description="[-] QPs an update at most, each linearised about the last one's plan.")
    tolerance: NonNegative = Field(
        0.01, description=(
            "[-] An update's QPs end where one moves no input by this share of its limit."))
    first_iterations: Annotated[int, Field(ge=1)] = Field(
        40, description="[-] QPs of the first update (it has no plan to start from).")
    max_iterations: Annotated[int, Field(ge=1)] = Field(
        4000, description=(
            "[-] The QP solver's iterations a solve may take; one that needs more keeps the "
            "last plan's input (counted in `mpc_fallbacks`)."))
    base_below_mps: NonNegative = Field(
        3.0, description=(
            "[m/s] With `guide = \"feedback\"`: below this speed of the centre of gravity "
            "the feedback law drives, unplanned."))
    tail_s: NonNegative = Field(
        2.5, description=(
            "[s] With `guide = \"feedback\"`: how long the feedback law drives after a "
            "plan's horizon in the prediction that judges the plan against the law."))
    terminal_lateral_m: NonNegative = Field(
        0.5, description=(
            "[m] With `guide = \"feedback\"`: inside the band |e_y| ≤ this, |e_ψ| ≤ "
            "`terminal_heading_deg`, |e_y'| ≤ `terminal_lateral_speed_mps` and |wz| ≤ "
            "`terminal_yaw_rate_rad_s` around the path the feedback law drives, unplanned "
            "(dual-mode MPC); 0: it plans everywhere."))
    terminal_heading_deg: NonNegative = Field(
        2.0, description="[deg] The terminal band's |e_ψ| (`terminal_lateral_m`).")
    terminal_yaw_rate_rad_s: NonNegative = Field(
        0.05, description=(
            "[rad/s] The terminal band's |wz| off the path's own turning "
            "(`terminal_lateral_m`)."))
    terminal_lateral_speed_mps: NonNegative = Field(
        0.5, description=(
            "[m/s] The terminal band's speed across the path, |e_y'| "
            "(`terminal_lateral_m`): a car on the path but sliding across it is planned for."))
    search_s: NonNegative = Field(
        10.0, description=(
            "[s] The impact's search: at the first update that plans, manoeuvres (wheel "
            "brakes, the steering ramped to a side or straight ahead, held "
            "`search_holds_s`) then the feedback law, each predicted this long; the best is "
            "driven where it beats the law's peak by `search_margin_m`, then what "
            "`after_search` says. 0: no search."))
    search_holds_s: list[Positive] = Field(
        [0.1, 0.2, 0.3, 0.5], min_length=1,
        description="[s] How long the search's manoeuvres hold (each a whole number of `dt_s`).")
    search_exact: Annotated[int, Field(ge=1)] = Field(
        3, description=(
            "[-] The search's best manoeuvres, predicted at the rollouts' coarse step, that are "
            "predicted again at the run's own sub-step, as the run drives them."))
    search_margin_m: NonNegative = Field(
        0.3, description=(
            "[m] How much lower than the law's alone a manoeuvre's predicted peak |e_y| must "
            "be for the search to drive it."))
    after_search: Literal["plan", "law"] = Field(
        "plan", description=(
            "What drives after the search's manoeuvre: `plan`, the planner, as at any update; "
            "`law`, the feedback law for the rest of the run, as the search predicted it."))
    search_against: Literal["plan", "law"] = Field(
        "plan", description=(
            "What the search's manoeuvre must beat besides the law's peak by "
            "`search_margin_m`: `plan`, the first update's plan, the law after it, predicted "
            "as far; `law`, the law alone."))
    guide: Literal["feedback", "first", "none"] = Field(
        "feedback", description=(
            "The plan an update may start from besides the last one, shifted: `feedback`, at "
            "every update the feedback law's inputs from the state then (the cheaper of the "
            "two is iterated on); `first`, at the first update only; `none`, neither."))

    def spec(self):
        from postcrash.control.mpc import MpcSpec

        keys = self.model_dump()
        keys["search_holds_s"] = tuple(keys["search_holds_s"])
        return MpcSpec(**keys)


class ControlSection(Section):
    """The recovery controller (DESIGN §3.8); the law's fields are the paper's (heuristic, and
    tuned's starting point)."""

    kind: Literal["heuristic", "none", "brake", "feedback", "tuned", "mpc"] = Field(
        "heuristic", description=(
            "The controller: `heuristic` (the paper's law), `none`, `brake`, `feedback` (LQR),"
            " `tuned` (the paper's law tuned at the impact) or `mpc` (model-predictive)."))
    preset: str | None = Field(
        None, description=(
            "A Table 2 preset of the paper's law (`paper-case1-generalized`, `paper-"
            'case1-reference`, `paper-case2-generalized`, `paper-case2-reference`); the '
            'fields below override it.'))
    k_dir: float | None = Field(
        None, description="[-] K_dir, the steering direction (+1 or −1) of the paper's law.")
    a1_deg: float | None = Field(
        None, description="[deg] A1, the first steering pulse's amplitude.")
    k1: float | None = Field(
        None, description="[-] K1: the second pulse's amplitude is A2 = K1·A1.")
    tau0: NonNegative | None = Field(
        None, description='[s] τ0, start of the first steering pulse (τ0 < τ1 ≤ τ2 < τ3).')
    tau1: NonNegative | None = Field(None, description='[s] τ1, end of the first steering pulse.')
    tau2: NonNegative | None = Field(
        None, description='[s] τ2, start of the second steering pulse.')
    tau3: NonNegative | None = Field(None, description='[s] τ3, end of the second steering pulse.')
    a_c: float | None = Field(None, description="[N] A_c, the tractive-force pulse's amplitude.")
    tau_c1: NonNegative | None = Field(
        None, description='[s] τc1, start of the force pulse (τc1 < τc2).')
    tau_c2: NonNegative | None = Field(None, description='[s] τc2, end of the force pulse.')
    f_i: float | None = Field(
        None, description=(
            '[N] F_i, the holding force; default K_d·vx0²/2, which holds vx0 at zero '
            'steering.'))
    feedforward: bool = Field(
        True, description=(
            "Heuristic: add the steady-state steering δ = κ·(L + K_us·vx²) for the path's "
            'curvature (zero on a straight path).'))
    rate_hz: Positive = Field(
        100.0, description=(
            '[Hz] Closed-loop update rate (a whole number of sub-steps); `mpc`: default 10.'))
    max_steer_rad: Positive = Field(
        0.5, description='[rad] Feedback: the steering angle it commands at most.')
    max_steer_rate_rad_s: Positive = Field(
        0.6, description=(
            "[rad/s] Feedback: the steering rate it commands at most (0.6, a driver's "
            'fastest).'))
    brake_decel_mps2: Positive = Field(
        6.0, description='[m/s²] Brake: the deceleration of the multi-collision brake.')
    brake_until_mps: NonNegative = Field(
        10.0 / 3.6, description='[m/s] Brake: released at this speed (10 km/h).')
    design_model: Literal["generalized", "reference_3dof"] | None = Field(
        None, description=(
            "The model the feedback's gains and tuned's law are designed on (`generalized` or"
            " `reference_3dof`); default the run's own."))
    tune_budget: Annotated[int, Field(gt=0)] = Field(
        1600, description='[runs] Tuned: model runs the differential-evolution search may take.')
    tune_seed: Annotated[int, Field(ge=0)] = Field(
        0, description="[-] Tuned: the search's random seed.")
    tune_substep: Positive = Field(
        0.01, description="[s] Tuned: the search's RK4 step (must divide `duration`).")

    mpc: MpcSection = Field(
        default_factory=MpcSection, description="`mpc`: its horizon, weights and budget.")

    wheel_brakes: bool | None = Field(
        None, description=(
            "Each wheel braked on its own, as ESC does (DESIGN §3.10): the yaw rate and the "
            "sideslip stabilised by braking one side harder. Default: on for `feedback` and "
            "`brake`, off for the others (which cannot take it); `false` gives the runs "
            "without it, bit for bit."))

    @model_validator(mode="before")
    @classmethod
    def _mpc_rate(cls, data):
        """The MPC's update rate: 10 Hz unless given."""
        if isinstance(data, dict) and data.get("kind") == "mpc" and "rate_hz" not in data:
            return {**data, "rate_hz": 10.0}
        return data

    @model_validator(mode="after")
    def _complete_and_ordered(self) -> ControlSection:
        if self.preset is not None and self.preset not in control.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {names(control.PRESETS)}")
        if self.wheel_brakes and self.kind not in control.WHEEL_BRAKING_KINDS:
            raise ValueError(f"wheel_brakes|true|false for kind {self.kind!r} (the kinds that "
                             f"brake single wheels: {', '.join(control.WHEEL_BRAKING_KINDS)})")
        if self.kind == "mpc" and self.mpc.dt_s is not None:
            periods = self.mpc.dt_s * self.rate_hz
            if abs(periods - round(periods)) > 1e-9 or round(periods) < 1:
                raise ValueError(f"mpc.dt_s|{self.mpc.dt_s}|a whole number of update periods "
                                 f"(1 / rate_hz = {1.0 / self.rate_hz:g} s)")
        if self.kind in ("none", "brake", "feedback", "mpc"):
            return self
        if self.kind == "tuned" and self.preset is None:
            return self  # the search starts from TUNE_START
        if self.preset is None:
            missing = [k for k in _LAW_FIELDS if getattr(self, k) is None]
            if missing:
                raise ValueError(f"{missing[0]}|missing|a value, or a control preset")
        law = self.law()
        if not law.tau0 < law.tau1 <= law.tau2 < law.tau3:
            raise ValueError(f"tau0|{law.tau0}, tau1 {law.tau1}, tau2 {law.tau2}, tau3 "
                             f"{law.tau3}|tau0 < tau1 <= tau2 < tau3")
        if not law.tau_c1 < law.tau_c2:
            raise ValueError(f"tau_c1|{law.tau_c1}, tau_c2 {law.tau_c2}|tau_c1 < tau_c2")
        return self

    def law(self) -> RecoveryLaw:
        """The paper's law of a "heuristic" or "none" section; tuned's starting point."""
        if self.preset is not None:
            base = control.PRESETS[self.preset]
        else:
            base = control.PRESETS[TUNE_START] if self.kind == "tuned" else RecoveryLaw()
        overrides = {k: getattr(self, k) for k in (*_LAW_FIELDS, "f_i")
                     if getattr(self, k) is not None}
        kind = self.kind if self.kind in ("heuristic", "none") else "heuristic"
        if kind != base.kind:
            overrides["kind"] = kind
        return base.with_overrides(**overrides) if overrides else base

    def spec(self) -> ControlSpec:
        return ControlSpec(
            kind=self.kind, law=self.law(), feedforward=self.feedforward, rate_hz=self.rate_hz,
            max_steer_rad=self.max_steer_rad, max_steer_rate_rad_s=self.max_steer_rate_rad_s,
            brake_decel_mps2=self.brake_decel_mps2, brake_until_mps=self.brake_until_mps,
            design_model=self.design_model, tune_budget=self.tune_budget,
            tune_seed=self.tune_seed, tune_substep=self.tune_substep,
            wheel_brakes=self.wheel_brakes,
            mpc=self.mpc.spec() if self.kind == "mpc" else None)
