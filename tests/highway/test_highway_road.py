"""postcrash's vectorized neighbour search answers as highway-env's own does."""

import gymnasium as gym
import numpy as np
from highway_env.road.road import Road

import postcrash  # noqa: F401
from postcrash.highway import ENV_ID
from postcrash.highway.road import FastRoad


def test_neighbour_search_matches_highway_env():
    env = gym.make(ENV_ID, config={"vehicles_count": 25, "lanes_count": 4})
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        road = env.unwrapped.road
        assert isinstance(road, FastRoad)  # the wrapper gave highway-fast-v0's road the search
        rng = np.random.default_rng(seed)
        for _ in range(20):
            # Jitter the traffic so that vehicles straddle lanes and sit on window edges.
            for v in road.vehicles:
                v.position = v.position + rng.normal(0.0, [8.0, 1.2])
                v.on_state_update()
            for v in road.vehicles:
                for lane_index in {v.lane_index, *road.network.side_lanes(v.lane_index)}:
                    assert road.neighbour_vehicles(v, lane_index) == \
                        Road.neighbour_vehicles(road, v, lane_index)
                    checked += 1
    assert checked > 1000
