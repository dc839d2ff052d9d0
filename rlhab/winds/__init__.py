"""WindPair: what the simulator reads, where it comes from, and how data is built and fetched.

Layers, each importing only those before it:

    atmosphere   US Standard Atmosphere 1976 (pressure <-> altitude)
    field        WindField: dense arrays on an altitude grid, batched lookups (no IO)
    layout       the ERA5/CDS netCDF layout: canonicalize on ingest, the one writer
    areas        named fetch areas (regions.json, extendable in $RLHAB_HOME/regions.json)
    build/       data builders: the embedded default, perturbations, radiosonde truth winds
    era5/        the ERA5 fetcher (request, credentials, client, merge, fetch)
    sources      embedded:NAME | store:NAME | path -> the forecast/truth pair of a profile
"""

from rlhab.winds.field import UNIX_EPOCH, ColumnCache, WindField
from rlhab.winds.layout import canonicalize, field_from_dataset
from rlhab.winds.sources import (
    WindPair,
    load_wind_field,
    load_winds,
    observation_levels_km,
    open_wind_dataset,
    resolve_wind_path,
    truth_grid_km,
)


__all__ = [
    "UNIX_EPOCH", "ColumnCache", "WindField", "WindPair", "canonicalize", "field_from_dataset",
    "load_wind_field", "load_winds", "observation_levels_km", "open_wind_dataset", "resolve_wind_path", "truth_grid_km",
]
