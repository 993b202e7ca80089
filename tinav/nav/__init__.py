"""Navigation on a house's floor.

- :mod:`~tinav.nav.geodesic`: geodesic distances on the scene's navigability grid (Dijkstra, cached fields);
- :mod:`~tinav.nav.grid_graph`: the 32-connected lattice under them (a grid's graph and snapping tables, cached);
- :mod:`~tinav.nav.follower`: the shortest-path follower, VLN-CE's oracle.
"""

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
    "DistanceField",
    "ShortestPathFollower",
    "clear_cache",
    "coverage_counts",
    "distance_each",
    "distance_field",
    "geodesic_distance",
    "reachable",
    "segments_free",
]
