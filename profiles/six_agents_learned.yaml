# six_agents.yaml (the paper's six balloons over central New Mexico in July) with the learning
# settings that flew best in our study (docs/demonstrations.md, "Measured": one seed, 100 k steps;
# not yet shown to reach the planner). Every key not marked "changed" is as in six_agents.yaml.
# Every key is documented in rlhab/profile/sections.py; `rlhab profile show six_agents.yaml` prints the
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
  kind: waypoint              # changed: each balloon sees its own Lloyd waypoint and signed wind angles to it (the paper's kind can only aim at the centre)

reward:
  coverage_weight: 10.0
  dispersion_weight: 3.0

# QMIX (rlhab train). The paper's settings are in the comments. On six_agents.yaml with them
# (1-minute decisions, lr 1e-6, 4 x 256 layers, raw rewards, epsilon over 2 M steps) the greedy
# group TWR stayed at 0.13-0.19 for 400 k steps (1-minute decisions with lr 5e-4 and 128 x 128:
# the same, over 300 k); the values used here reach 0.58 after 100 k steps and 0.72 after 300 k,
# and 0.727 on the baseline's 100 episodes of seed 0 (baseline: 0.749) within 2 M steps, 13 min on
# one core. Every key: rlhab/profile/sections.py QMIXSection.
qmix:
  mixer: qmix
  total_steps: 2000000          # environment steps; paper: 20 M (converging near 5 M)
  decision_interval_steps: 10   # an action is held 10 minutes, like the baseline's waypoints; paper: 1
  lr: 0.0005                    # paper: 1e-6
  batch_size: 128               # paper: 128
  buffer_size: 1000000          # decisions; paper: 1e6 (stored compactly: positions, not observations)
  gamma: 0.99                   # per decision
  reward_scale: 0.01            # TD targets of order 100 instead of 10,000; paper: 1
  epsilon_start: 1.0            # paper: 1.0
  epsilon_end: 0.05             # paper: 0.05
  epsilon_decay_steps: 500000   # environment steps; paper: 2 M
  target_update_interval: 200   # updates between hard copies of the target networks
  hidden_sizes: [128, 128]      # paper: [256, 256, 256, 256]
  mixer_embed_dim: 64           # paper: 64
  num_envs: 64                  # episodes simulated at once
  updates_per_env_step: 0.025   # 1 update per 40 environment steps (4 decisions of 64 episodes: 16 updates)
  learning_starts: 10000
  eval_interval_steps: 100000
  eval_episodes: 16
  checkpoint_interval_steps: 100000
  demonstrations: lookahead     # changed: the planner flies episodes of the training distribution into the replay first (never evaluation episodes)
  demonstration_episodes: 64    # changed: 64 x 288 = 18,432 replay rows, kept all run; ~2 s of one core an episode to fly
  demo_loss: margin             # changed: DQfD's large-margin loss pulls each balloon's Q-values toward the planner's choice
  bc_pretrain_updates: 1000     # changed: behaviour cloning on the demonstrations before the first step, so exploration starts from the planner's flight
