# Eleven balloons covering a 150 km circle over central New Mexico in July (the paper's set-up).
# An overlay on the defaults (rlhab/profile/sections.py; docs/profiles.md lists them beside the
# paper's values): only what differs is written here. `rlhab profile show eleven_agents.yaml` prints the
# whole resolved profile.
agents: 11
seed: 0

qmix:
  decision_interval_steps: 10   # an action is held 10 minutes, like the baseline's waypoints; paper: 1
