# Six balloons covering a 150 km circle over central New Mexico in July (the paper's set-up).
# Every key is documented in rlhab/profile.py; `rlhab profile show six_agents.yaml` prints the
# resolved profile with defaults filled in.
agents: 6
seed: 0

region:
  name: sw-us
  # Albuquerque, NM: July stratospheric winds here reverse with height (westerlies below ~18.5 km,
  # easterlies above), which is what makes station keeping possible, and four IGRA2 radiosonde
  # stations (Albuquerque, Santa Teresa, Flagstaff, Tucson) lie within ~600 km for truth winds.
  center_lat: 35.0
  center_lon: -106.6
  coverage_radius_km: 150.0   # R = 3 x the 50 km station-keeping radius
  sensor_radius_km: 50.0

episode:
  steps: 2880                 # 48 h
  dt_s: 60.0
  altitude_km: [15.0, 25.0]

winds:
  forecast: embedded:sw-us-july         # what agents observe (ERA5-like)
  truth: embedded:sw-us-july-truth      # what moves them (forecast + correlated error)

observation:
  levels: 37

reward:
  coverage_weight: 10.0
  dispersion_weight: 3.0
