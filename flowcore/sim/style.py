"""Town styles: the knobs that make twin 01 a fast road through fields and twin 07 a city.

Twins 00-10 take the style of the KITTI odometry sequence with the same number (from the
published descriptions of those drives: 01 is a highway, 03/04 country roads, the rest
residential or urban); 11-21 draw one from their seed. A style is data only: the layout,
traffic and ego modules read it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class RoadProfile:
    """Cross-section of every road, lateral offsets from the centre line (left positive), m."""

    lane_m: float = 3.0
    centre_line_m: float = 0.12
    edge_line_m: float = 0.12
    parking_m: float = 2.0
    sidewalk_m: float = 2.2
    curb_m: float = 0.12

    @property
    def half_width_m(self) -> float:
        """Centre line to curb."""
        return self.centre_line_m / 2 + self.lane_m + self.edge_line_m + self.parking_m

    @property
    def lane_centre_m(self) -> float:
        """|offset| of a lane's centre."""
        return self.centre_line_m / 2 + self.lane_m / 2

    @property
    def outer_m(self) -> float:
        """Centre line to the back of the sidewalk."""
        return self.half_width_m + self.sidewalk_m


@dataclass(frozen=True)
class TownStyle:
    """Everything that differs between twins except the random draws themselves."""

    name: str
    road: RoadProfile = RoadProfile()
    # route: straights between turns, sharp (intersection) and gentle curves
    straight_m: tuple[float, float] = (60.0, 260.0)
    p_sharp_turn: float = 0.45
    sharp_radius_m: tuple[float, float] = (11.0, 18.0)
    gentle_radius_m: tuple[float, float] = (60.0, 250.0)
    gentle_angle_deg: tuple[float, float] = (12.0, 45.0)
    # ego and traffic speeds, m/s
    ego_cruise_mps: float = 10.0
    traffic_cruise_mps: float = 10.5
    p_stop_at_side_street: float = 0.35
    stop_dwell_s: tuple[float, float] = (3.0, 15.0)
    # static world along each road side
    p_building: float = 0.9
    building_setback_m: tuple[float, float] = (0.5, 4.0)
    building_len_m: tuple[float, float] = (9.0, 26.0)
    building_depth_m: tuple[float, float] = (8.0, 14.0)
    building_height_m: tuple[float, float] = (7.0, 18.0)
    building_gap_m: tuple[float, float] = (0.0, 4.0)
    tree_spacing_m: tuple[float, float] = (7.0, 14.0)
    p_tree: float = 0.65
    p_fence: float = 0.4
    p_wall: float = 0.25
    p_hedge: float = 0.25
    pole_spacing_m: tuple[float, float] = (22.0, 40.0)
    p_parked: float = 0.85
    p_backdrop: float = 0.6
    p_clutter: float = 0.7
    p_fill_building: float = 0.8
    p_fill_tree: float = 0.15
    clutter_spacing_m: tuple[float, float] = (2.0, 8.0)
    side_street_m: tuple[float, float] = (110.0, 260.0)
    # traffic
    oncoming_headway_s: tuple[float, float] = (2.0, 6.0)
    n_leaders: int = 3
    n_followers: int = 2
    cyclist_headway_s: tuple[float, float] = (15.0, 45.0)
    walkers_per_100m: float = 2.0
    crossings_per_100m: float = 1.2
    cross_traffic_headway_s: tuple[float, float] = (6.0, 20.0)


RESIDENTIAL = TownStyle("residential")
URBAN = replace(
    RESIDENTIAL,
    name="urban",
    building_setback_m=(0.0, 1.0),
    building_gap_m=(0.0, 2.0),
    building_height_m=(10.0, 22.0),
    p_building=0.95,
    p_backdrop=0.9,
    p_clutter=0.6,
    p_fill_building=0.95,
    p_fill_tree=0.05,
    p_tree=0.45,
    p_fence=0.1,
    p_hedge=0.05,
    walkers_per_100m=3.0,
    crossings_per_100m=1.6,
    ego_cruise_mps=9.0,
)
RURAL = replace(
    RESIDENTIAL,
    name="rural",
    road=RoadProfile(parking_m=0.6, sidewalk_m=1.8),
    p_building=0.3,
    building_setback_m=(3.0, 12.0),
    building_height_m=(5.0, 10.0),
    building_gap_m=(6.0, 40.0),
    tree_spacing_m=(4.0, 9.0),
    p_tree=0.85,
    p_hedge=0.45,
    p_parked=0.1,
    p_backdrop=0.1,
    p_clutter=0.05,
    p_fill_building=0.12,
    p_fill_tree=0.5,
    p_sharp_turn=0.25,
    straight_m=(120.0, 400.0),
    side_street_m=(250.0, 600.0),
    walkers_per_100m=0.4,
    crossings_per_100m=0.2,
    ego_cruise_mps=13.0,
    traffic_cruise_mps=13.5,
    p_stop_at_side_street=0.15,
)
HIGHWAY = replace(
    RURAL,
    name="highway",
    road=RoadProfile(lane_m=3.75, parking_m=2.5, sidewalk_m=1.5),
    p_building=0.08,
    p_fence=0.5,
    p_wall=0.3,
    p_tree=0.7,
    p_sharp_turn=0.0,
    gentle_radius_m=(400.0, 1200.0),
    gentle_angle_deg=(5.0, 25.0),
    straight_m=(300.0, 900.0),
    side_street_m=(1e9, 2e9),
    p_parked=0.0,
    p_backdrop=0.0,
    p_clutter=0.0,
    p_fill_building=0.0,
    p_fill_tree=0.4,
    walkers_per_100m=0.0,
    crossings_per_100m=0.0,
    cyclist_headway_s=(1e9, 2e9),
    ego_cruise_mps=21.0,
    traffic_cruise_mps=23.0,
    oncoming_headway_s=(1.5, 5.0),
    p_stop_at_side_street=0.0,
)

# KITTI odometry 00-10 by the character of the real drive
_KITTI_STYLE = {
    0: RESIDENTIAL,
    1: HIGHWAY,
    2: RURAL,
    3: RURAL,
    4: RURAL,
    5: RESIDENTIAL,
    6: RESIDENTIAL,
    7: URBAN,
    8: RESIDENTIAL,
    9: RESIDENTIAL,
    10: RESIDENTIAL,
}


def style_for(seq_num: int, rng: np.random.Generator) -> TownStyle:
    """The style of twin ``seq_num``; ids past 10 draw urban, residential or rural."""
    if seq_num in _KITTI_STYLE:
        return _KITTI_STYLE[seq_num]
    return (URBAN, RESIDENTIAL, RESIDENTIAL, RURAL)[int(rng.integers(4))]
