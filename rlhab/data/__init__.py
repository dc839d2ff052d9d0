"""Where winds come from: the embedded default, ERA5 downloads, radiosonde-built truth fields."""
