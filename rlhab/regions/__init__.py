"""The coverage region's geometry, built once from a profile's `region` section.

`build_region(section)` is the one factory: ``shape: circle`` gives a `CircleRegion` (the
coverage circle exactly as before), ``shape: polygon`` a `PolygonRegion` from
``region.polygon`` ([lat, lon] vertices) or ``region.geojson`` (a Polygon or MultiPolygon,
holes allowed); ``region.no_fly`` (polygons or a GeoJSON path) gives the no-fly zones of either.

**The frame.** Vertices go from lat/lon to the simulator's frame once, with the frame's own map
(`rlhab.geometry.frame.latlon_to_xy`, equirectangular about the profile's centre). That map is
affine in (lon, lat), so a straight edge in lon/lat -- what an edge means in GeoJSON (RFC 7946
§3.1.1) and what state borders along parallels and meridians are -- stays straight, and "a
balloon is inside" in the frame is exactly "its latitude/longitude is inside the polygon": no
error at all. A true projection (e.g. azimuthal equidistant about the centre) would bend those
edges while the balloons' positions stay in the frame: on the New Mexico profile its straight
chords would put the 37 N border up to ~4 km off the parallel the balloons are tested against.

What the flat frame does distort is length east-west away from the centre's latitude (north-south
lengths and every membership test are exact): a frame km east-west is cos(lat0) / cos(lat) ground
km. Measured against pyproj's WGS84 geodesics: for a region 1,000 km across centred at 35 N,
frame east-west distances are 5.1 % short at its southern edge and 5.9 % long at its northern,
and its frame area is 0.11 % off the geodesic area; for New Mexico (`profiles/new_mexico.yaml`,
630 km north-south) -3.3 % / +3.4 % at the edges and 0.36 % in area (`tests/test_regions.py`
checks these numbers). Sensor footprints and separations inherit that east-west scale; areas and
shares (the coverage metrics) are good to a fraction of a percent.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import shapely

from rlhab.geometry.frame import latlon_to_xy
from rlhab.regions.parse import outline_lonlat, section_no_fly
from rlhab.regions.region import CircleRegion, PolygonRegion, Region


def to_frame(geom_lonlat, lat0: float, lon0: float):
    """A shapely geometry in (lon, lat) degrees -> the same in frame km (x east, y north)."""

    def move(coords: np.ndarray) -> np.ndarray:
        x, y = latlon_to_xy(coords[:, 1], coords[:, 0], lat0, lon0)
        return np.stack([x, y], axis=-1)

    return shapely.transform(geom_lonlat, move)


@lru_cache(maxsize=16)
def build_region(section) -> Region:
    """The region of a profile's (frozen, hashable) `region` section."""
    lat0, lon0 = float(section.center_lat), float(section.center_lon)
    zones = section_no_fly(section)
    no_fly = None if zones is None else to_frame(zones, lat0, lon0)
    if section.shape == "circle":
        return CircleRegion(section.coverage_radius_km, lat0, lon0, no_fly)
    return PolygonRegion(to_frame(outline_lonlat(section), lat0, lon0), lat0, lon0, no_fly)


def as_region(region) -> Region:
    """A Region as given, or the circle of a radius in km (what the functions took before regions)."""
    return region if isinstance(region, Region) else CircleRegion(float(region))


__all__ = ["CircleRegion", "PolygonRegion", "Region", "as_region", "build_region", "to_frame"]
