"""Making a scenario: procedural, laid along a KITTI poses file, or replaying KITTI tracking.

Every random draw comes from a generator seeded by (seed, sequence number, component), so
changing, say, the traffic code leaves the town of a twin as it was.
"""

from __future__ import annotations

import numpy as np

from flowcore.conventions import invert_se3
from flowcore.errors import SequenceNotFoundError
from flowcore.sim.ego import EgoTrack, ego_profile, procedural_ego
from flowcore.sim.layout import lay_out
from flowcore.sim.lidar import LidarConfig
from flowcore.sim.plan import TownPlan, ego_stops, place_side_streets, procedural_main
from flowcore.sim.rig import TWIN_CALIB
from flowcore.sim.scenario import Scenario
from flowcore.sim.style import style_for
from flowcore.sim.traffic import make_traffic
from flowcore.sim.world import World

# frames per twin: KITTI odometry's lengths for 00-10, 1000 for 11-21
KITTI_LENGTHS = {
    0: 4541,
    1: 1101,
    2: 4661,
    3: 801,
    4: 271,
    5: 2761,
    6: 1101,
    7: 1101,
    8: 4071,
    9: 1591,
    10: 1201,
}
MAX_ID = 21
START_S_M = 80.0  # the procedural ego starts this far along its road, so the town is behind it too

PART_ROUTE, PART_STYLE, PART_LAYOUT, PART_EGO, PART_TRAFFIC, PART_STREETS = range(6)


def parse_seq_id(seq_id: str | int) -> tuple[str, int]:
    """``"9"``, ``9`` or ``"09"`` -> ``("09", 9)``; SequenceNotFoundError outside 00-21."""
    s = str(seq_id).strip()
    if not s.isdigit() or not 0 <= int(s) <= MAX_ID:
        raise SequenceNotFoundError(
            f"twin sequence {seq_id!r} does not exist (ids are 00-{MAX_ID:02d})"
        )
    return f"{int(s):02d}", int(s)


def default_length(seq_num: int) -> int:
    return KITTI_LENGTHS.get(seq_num, 1000)


def component_rng(seed: int, seq_num: int, part: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(seq_num), part, 0x7315])


def procedural_ego_track(seq_id: str | int, seed: int = 0) -> tuple[TownPlan, EgoTrack]:
    """The roads and the ego of procedural twin ``seq_id``, without building the town (cheap)."""
    name, num = parse_seq_id(seq_id)
    n = default_length(num)
    style = style_for(num, component_rng(seed, num, PART_STYLE))
    duration = (n - 1) * 0.1
    length = START_S_M + style.ego_cruise_mps * 1.2 * duration + 400.0
    main = procedural_main(component_rng(seed, num, PART_ROUTE), style, length)
    streets_rng = component_rng(seed, num, PART_STREETS)
    streets = place_side_streets(streets_rng, style, main, (30.0, main.length_m - 30.0))
    # the ego covers some 70-95 % of its cruise distance (stops and turns slow it)
    driven = (START_S_M + 50.0, START_S_M + 0.65 * style.ego_cruise_mps * duration)
    plan = TownPlan(style, main, streets, ego_stops(streets_rng, style, streets, driven=driven))
    ego = procedural_ego(
        plan, ego_profile(plan, component_rng(seed, num, PART_EGO)), n, start_s=START_S_M
    )
    s_end = float(ego.profile.s_at(duration))
    if s_end > main.length_m - 150.0:
        raise AssertionError(
            f"twin {name}: ego reaches {s_end:.0f} m of a {main.length_m:.0f} m road"
        )
    return plan, ego


def procedural(seq_id: str | int, seed: int = 0, *, lidar: LidarConfig = LidarConfig()) -> Scenario:
    """Twin ``seq_id`` as generated from its id and seed alone."""
    name, num = parse_seq_id(seq_id)
    plan, ego = procedural_ego_track(name, seed)
    duration = (ego.n_frames - 1) * 0.1
    world = World(plan, lay_out(plan, component_rng(seed, num, PART_LAYOUT)))
    agents = make_traffic(plan, ego.profile, duration + 1.0, component_rng(seed, num, PART_TRAFFIC))
    # output world: camera 0 of frame 0, as KITTI's poses files
    T_world_from_map = TWIN_CALIB.T_cam0_from_lidar @ invert_se3(ego.T_map_from_lidar[0])
    T_world_from_lidar = T_world_from_map @ ego.T_map_from_lidar
    return Scenario(
        name,
        int(seed),
        ego.T_map_from_lidar,
        T_world_from_map,
        T_world_from_lidar,
        TWIN_CALIB,
        world,
        agents,
        lidar,
        "procedural",
    )
