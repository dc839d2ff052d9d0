agents: 3
seed: 0
region:
  name: sw-us
  center_lat: 35.0
  center_lon: -106.6
  coverage_radius_km: 150.0
  sensor_radius_km: 50.0
episode:
  steps: 240
  dt_s: 60.0
  altitude_km:
  - 15.0
  - 25.0
winds:
  forecast: embedded:sw-us-july
  truth: embedded:sw-us-july-truth
  truth_grid_km: 0.25
observation:
  levels: 37
  wind_speed_scale_mps: 30.0
reward:
  kind: paper
  coverage_weight: 10.0
  dispersion_weight: 3.0
dynamics:
  descend_mps:
  - -2.8
  - 0.3
  maintain_mps:
  - 0.0
  - 1.25
  ascend_mps:
  - 1.8
  - 0.14
baseline:
  controller: greedy
  lookahead:
    horizon_h: 4.0
    replan_interval_steps: 120
    segments: 3
    altitudes: 6
    plan_step_s: 600.0
    objective: waypoint
  lloyd_iterations: 20
  reassign_interval_steps: 10
  hysteresis_deg: 15.0
  altitude_tolerance_km: 0.15
qmix:
  mixer: qmix
  agent_net: mlp
  train_agents: null
  total_steps: 1920
  lr: 0.0005
  lr_end: null
  lr_decay_steps: 2000000
  batch_size: 16
  buffer_size: 1000
  gamma: 0.99
  decision_interval_steps: 5
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_decay_steps: 960
  target_update_interval: 5
  tau: 0.0
  hidden_sizes:
  - 16
  mixer_embed_dim: 8
  num_envs: 4
  updates_per_env_step: 0.25
  grad_clip: 10.0
  learning_starts: 240
  reward_scale: 0.01
  eval_interval_steps: 960
  eval_episodes: 2
  checkpoint_interval_steps: 960
  log_interval_steps: 240
name: six_agents.yaml
