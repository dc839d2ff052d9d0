"""The paper's yardstick: Voronoi partition + Lloyd's relaxation waypoints, greedy forecast-only altitude control."""

from rlhab.baseline.run import BaselineResult, run_baseline
from rlhab.controllers.greedy import VoronoiController
from rlhab.geometry.voronoi import cell_polygons, clipped_cells, lloyd_relaxation

__all__ = ["BaselineResult", "VoronoiController", "cell_polygons", "clipped_cells", "lloyd_relaxation", "run_baseline"]
