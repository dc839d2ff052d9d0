# Six balloons covering the state of New Mexico in July: a non-convex polygon (the bootheel in the
# south-west) with one no-fly zone. The outline and the zone are APPROXIMATE (a handful of
# vertices), good for research runs, not for navigation. An overlay on the defaults
# (rlhab/profile/sections.py; docs/profiles.md): only what differs is written here.
# `rlhab profile show new_mexico.yaml` prints the whole resolved profile; the winds are the
# defaults (embedded:sw-us-july), whose synthetic grid (25-45 N, 118.6-94.6 W) holds the state.
agents: 6
seed: 0

region:
  # name: sw-us (the default): fetch-era5 --region sw-us (25-45 N, 125-95 W) holds the state and the drift margin
  shape: polygon
  # the frame's origin: the middle of the state's bounding box
  center_lat: 34.17
  center_lon: -106.03
  polygon:                    # [lat, lon], clockwise from the north-west corner (Four Corners)
    - [37.00, -109.05]
    - [37.00, -103.00]
    - [32.00, -103.06]
    - [32.00, -106.62]        # El Paso: the border turns south along the Rio Grande ...
    - [31.78, -106.53]
    - [31.78, -108.21]        # ... and west along 31.78 N to the bootheel
    - [31.33, -108.21]
    - [31.33, -109.05]
  no_fly:
    # White Sands Missile Range, APPROXIMATE box (32.3-33.8 N, 106.2-106.7 W) -- restricted airspace
    - [[33.8, -106.7], [33.8, -106.2], [32.3, -106.2], [32.3, -106.7]]

reward:
  no_fly_weight: 10.0         # as much as the coverage term: a balloon in the zone loses what being inside earns

qmix:
  decision_interval_steps: 10   # six_agents.yaml's: an action is held 10 minutes; paper: 1
