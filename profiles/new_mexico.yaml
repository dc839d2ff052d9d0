# Six balloons covering the state of New Mexico in July: a non-convex polygon (the bootheel in the
# south-west) with one no-fly zone. Every key is documented in rlhab/profile/sections.py; `rlhab profile
# show new_mexico.yaml` prints the resolved profile. The outline and the zone are APPROXIMATE
# (a handful of vertices), good for research runs, not for navigation.
agents: 6
seed: 0

region:
  name: sw-us                 # fetch-era5 --region sw-us (25-45 N, 125-95 W) holds the state and the drift margin
  shape: polygon
  # the frame's origin: the middle of the state's bounding box
  center_lat: 34.17
  center_lon: -106.03
  sensor_radius_km: 50.0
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

episode:
  steps: 2880                 # 48 h
  dt_s: 60.0
  altitude_km: [15.0, 25.0]

winds:
  forecast: embedded:sw-us-july         # synthetic; its grid (25-45 N, 118.6-94.6 W) holds the state
  truth: embedded:sw-us-july-truth

observation:
  levels: 37

reward:
  coverage_weight: 10.0
  dispersion_weight: 3.0
  no_fly_weight: 10.0         # as much as the coverage term: a balloon in the zone loses what being inside earns

# QMIX (rlhab train): six_agents.yaml's settings (see the comments there).
qmix:
  mixer: qmix
  total_steps: 2000000
  decision_interval_steps: 10
  lr: 0.0005
  batch_size: 128
  buffer_size: 1000000
  gamma: 0.99
  reward_scale: 0.01
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_decay_steps: 500000
  target_update_interval: 200
  hidden_sizes: [128, 128]
  mixer_embed_dim: 64
  num_envs: 64
  updates_per_env_step: 0.025
  learning_starts: 10000
  eval_interval_steps: 100000
  eval_episodes: 16
  checkpoint_interval_steps: 100000
