"""The paper's yardstick, as the docs name it: Voronoi partition + Lloyd's relaxation waypoints, greedy
forecast-only altitude control. The controller lives in `rlhab.controllers.greedy`, the geometry in
`rlhab.geometry.voronoi`, the job (`run_baseline`) in `rlhab.jobs.baseline`."""

from rlhab.controllers.greedy import VoronoiController
from rlhab.geometry.voronoi import cell_polygons, clipped_cells, lloyd_relaxation

__all__ = ["VoronoiController", "cell_polygons", "clipped_cells", "lloyd_relaxation"]
