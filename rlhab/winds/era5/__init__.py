"""ERA5 pressure levels from the Climate Data Store (CDS), through the real `cdsapi` client.

request (check and split a request; no network) <- credentials <- merge (check and merge
parts) <- client (download, cache, resume, unzip) <- fetch (the whole fetch, which the CLI's
``rlhab fetch-era5`` calls). The merged datasets are written by `rlhab.winds.layout`.
"""

from rlhab.winds.era5.errors import CdsCredentialsError, CdsError, CdsRefusedError
from rlhab.winds.era5.fetch import Era5Result, fetch_era5
from rlhab.winds.era5.request import (
    DATASET,
    DEFAULT_LEVELS_HPA,
    DEFAULT_MAX_FIELDS,
    VARIABLES,
    Era5Output,
    Era5Part,
    Era5Plan,
    grid_size,
    parse_area,
    parse_band,
    parse_hours,
    parse_levels,
    parse_years,
    plan_era5,
    plan_rows,
)

__all__ = [
    "CdsCredentialsError", "CdsError", "CdsRefusedError", "DATASET", "DEFAULT_LEVELS_HPA", "DEFAULT_MAX_FIELDS",
    "Era5Output", "Era5Part", "Era5Plan", "Era5Result", "VARIABLES", "fetch_era5", "grid_size", "parse_area",
    "parse_band", "parse_hours", "parse_levels", "parse_years", "plan_era5", "plan_rows",
]
