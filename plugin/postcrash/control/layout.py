"""The two records every control kind shares with the compiled kernels.

A controller is a float64 *record* ``c`` (read only inside the kernel): a header common to
every kind, then the kind's own block from ``BLOCK`` on, laid out by the kind's module. Its
running state is a float64 array ``cs`` that the kernel updates and the owner of a run (a
Takeover, a batch row) keeps between host steps, so a run cut into host steps is the same run.
"""

NONE, HEURISTIC, EXTERNAL, FEEDBACK, BRAKE, PLANNED = range(6)
KIND_IDS = {"none": NONE, "heuristic": HEURISTIC, "external": EXTERNAL, "feedback": FEEDBACK,
            "brake": BRAKE, "mpc": PLANNED}
# The kinds whose updates are made outside the kernels, by a planner in Python (a QP solver
# cannot be called from compiled code): the kernel holds what the planner last set in the
# running state (steering and its rate, force, wheel brakes) and stops at each update
# (``takeover.Takeover``). For the kernel every such kind is one: PLANNED.
PLANNED_KINDS = ("mpc",)

# Header of the record.
KIND = 0
UPDATE_STEPS = 1  # sub-steps between two controller updates (1 / rate_hz)
MAX_STEER = 2  # rad
MAX_STEER_RATE = 3  # rad/s
FEEDFORWARD = 4  # 1: add the steady-state steering for the path's curvature (heuristic)
F_I = 5  # N, the holding force of the paper ("none", "heuristic", "external")
VX_REF = 6  # m/s, the speed a closed-loop kind holds: the speed at the impact
PREVIEW_S = 7  # s, curvature is read this far ahead at the current speed
WHEEL_BRAKES = 8  # 1: the kind brakes each wheel on its own (DESIGN §3.10), the brakes below
ROLLING = 9  # 1: the tyres have a rolling resistance the holding force makes up for (§3.6)
BLOCK = 10
N_CONTROL = 160

# The running state.
D_U = 0  # rad, steering at the last update
RATE = 1  # rad/s, steering rate held until the next update (the steering ramps)
T_U = 2  # s, time of the last update
F_U = 3  # N, tractive force held until the next update
PATH_I = 4  # the path segment of the last projection (where the next search starts)
D_FF = 5  # rad, feedforward steering held until the next update (heuristic)
STEER_IN = 6  # rad, "external": the caller's steering
FORCE_IN = 7  # N, "external": the caller's force on top of F_I
NEXT_K = 8  # global sub-step of the next update
D_ACT = 9  # rad, the steering the actuator gives (a state when its rate is limited)
# N, the four wheel brakes (front left, front right, rear left, rear right) held until the next
# update, with wheel brakes on.
B_FL, B_FR, B_RL, B_RR = 10, 11, 12, 13
N_CSTATE = 14
