# six_agents.yaml (the paper's six balloons over central New Mexico in July) with the learning
# settings that flew best in our study (docs/results.md, "A privileged expert: the planner on the truth winds").
# Every key marked "changed" differs from six_agents.yaml.
# An overlay on the defaults (rlhab/profile/sections.py; docs/profiles.md): only what differs is
# written here. `rlhab profile show six_agents_learned.yaml` prints the whole resolved profile.
agents: 6
seed: 0

observation:
  kind: waypoint              # changed: each balloon sees its own Lloyd waypoint and signed wind angles to it (the paper's kind can only aim at the centre)

qmix:
  total_steps: 1                # changed: no fine-tuning: the DAgger clone is the policy (one batched step, before learning starts); --steps N fine-tunes it for N steps (not yet measured with level actions)
  decision_interval_steps: 10   # as in six_agents.yaml: a decision lasts 10 minutes; paper: 1
  action: level                 # changed: an action is a target altitude (15, 17, ... 25 km, or hold) steered to every minute, as the planner steers, not a move held 10 minutes
  epsilon_start: 0.1            # changed: fine-tuning (--steps N) explores near the clone's own flight, not from random actions
  epsilon_end: 0.02             # changed
  epsilon_decay_steps: 200000   # changed
  eval_interval_steps: 50000    # changed: with --steps N, held-out evaluations every 50 k; best.pt is the best of them and of the clone
  demonstrations: lookahead     # changed: the planner flies episodes of the training distribution into the replay first (never evaluation episodes)
  demonstration_winds: truth    # changed: the planner that demonstrates and labels plans on the truth winds (a privileged expert; the policy still observes the forecast)
  demonstration_episodes: 64    # changed: 64 x 288 = 18,432 replay rows, kept all run; ~1-2 s of one core an episode to fly
  demo_loss: margin             # changed: DQfD's large-margin loss pulls each balloon's Q-values toward the planner's choice
  bc_pretrain_updates: 3000     # changed: behaviour cloning on the demonstrations before the first step, and again in each DAgger round
  dagger_rounds: 4              # changed: the clone flies 4 x 64 more episodes and the planner labels the states it reaches
