"""postcrash's highway, the environment ``postcrash/CollisionRecovery-v0`` stands for: its id,
highway-env's ``highway-fast-v0`` under it with postcrash's config, and the scenario it runs.

Three lanes, 20 vehicles, 10 Hz frames (a whole number of 1 ms sub-steps), a 1 Hz policy, the
ego in the middle lane held at 30 m/s (the speed the paper's presets are made for) with 120 m of
free lane ahead, and the paper's Case 1 impact at 5 s with its control preset. Constants only:
the scenario's checks, the making of an environment and the registered one's entry point
(``postcrash.highway.env``) read them without importing each other.
"""

ENV_ID = "postcrash/CollisionRecovery-v0"
BASE_ENV = "highway-fast-v0"
# highway-fast-v0's config for postcrash's highway.
HIGHWAY_CONFIG = {
    "lanes_count": 3,
    "vehicles_count": 20,
    "vehicles_density": 1.5,
    "simulation_frequency": 10,  # [Hz] a whole number of 1 ms sub-steps a frame
    "policy_frequency": 1,  # [Hz]
    "initial_lane_id": 1,
}
# The wrapper's scene on it.
HIGHWAY_SCENE = {"ego_speed": 30.0, "ego_clearance_m": 120.0}
DEFAULTS = {
    "duration": 20.0,
    "collision": {"time": 5.0, "vy0": 20.0, "wz0": 0.0},
    "control": {"kind": "heuristic", "preset": "paper-case1-generalized"},
    "highway": HIGHWAY_SCENE,
}
