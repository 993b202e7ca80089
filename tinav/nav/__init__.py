"""Navigation on a house's floor, and across a building's floors.

- :mod:`~tinav.nav.geodesic`: geodesic distances on the scene's navigability grid (Dijkstra, cached fields);
- :mod:`~tinav.nav.grid_graph`: the 32-connected lattice under them (a grid's graph and snapping tables, cached);
- :mod:`~tinav.nav.follower`: the shortest-path follower, VLN-CE's oracle;
- :mod:`~tinav.nav.floors`: a building's geodesics through its stairs, its shortest routes and their follower.
"""

from tinav.nav.floors import BuildingField, RouteFollower, building_field, goal_field
from tinav.nav.follower import ShortestPathFollower
from tinav.nav.geodesic import (
    SNAP_DISTANCE,
    DistanceField,
    clear_cache,
    coverage_counts,
    distance_each,
    distance_field,
    geodesic_distance,
    reachable,
    segments_free,
)

__all__ = [
    "SNAP_DISTANCE",
    "BuildingField",
    "DistanceField",
    "RouteFollower",
    "ShortestPathFollower",
    "building_field",
    "clear_cache",
    "coverage_counts",
    "distance_each",
    "distance_field",
    "geodesic_distance",
    "goal_field",
    "reachable",
    "segments_free",
]
