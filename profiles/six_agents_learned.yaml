# six_agents.yaml (the paper's six balloons over central New Mexico in July) with the learning
# settings that flew best in our study (docs/demonstrations.md, "Measured": one seed, 100 k steps;
# not yet shown to reach the planner). Every key marked "changed" differs from six_agents.yaml.
# An overlay on the defaults (rlhab/profile/sections.py; docs/profiles.md): only what differs is
# written here. `rlhab profile show six_agents_learned.yaml` prints the whole resolved profile.
agents: 6
seed: 0

observation:
  kind: waypoint              # changed: each balloon sees its own Lloyd waypoint and signed wind angles to it (the paper's kind can only aim at the centre)

qmix:
  decision_interval_steps: 10   # as in six_agents.yaml: an action is held 10 minutes; paper: 1
  demonstrations: lookahead     # changed: the planner flies episodes of the training distribution into the replay first (never evaluation episodes)
  demonstration_episodes: 64    # changed: 64 x 288 = 18,432 replay rows, kept all run; ~2 s of one core an episode to fly
  demo_loss: margin             # changed: DQfD's large-margin loss pulls each balloon's Q-values toward the planner's choice
  bc_pretrain_updates: 1000     # changed: behaviour cloning on the demonstrations before the first step, so exploration starts from the planner's flight
