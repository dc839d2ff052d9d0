"""Plane geometry of the region frame: the lat/lon <-> km frame and Voronoi/Lloyd partitions."""
