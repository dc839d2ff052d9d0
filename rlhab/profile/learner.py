"""The `qmix:` section of a profile: the learner's settings, their defaults and bounds."""

from __future__ import annotations

from typing import Annotated, Callable

from pydantic import AfterValidator, Field, ValidationInfo, field_validator, model_serializer

from rlhab.choices import ACTIONS, AGENT_NETS, DEMO_LOSSES, DEMO_WINDS, DEMONSTRATIONS, HYPER_ACTIVATIONS, MIXERS, STATE_NORMS, Registry
from rlhab.profile.base import _Section
from rlhab.profile.limits import MAX_AGENTS, MAX_LAYER_WIDTH, STEPS_MAX

def named(registry: Registry, test: Callable | None = None) -> type:
    """The type of a setting that names a choice: a name of `registry` (whose entry passes `test`),
    refused otherwise as ``unknown mixer (allowed: qmix, vdn, none)``."""
    return Annotated[str, AfterValidator(registry.checker(test))]


def _on(switch) -> bool:
    return switch.on


def _targets(action) -> bool:
    return action.targets


DEMO_KEYS = ("demonstrations", "demonstration_episodes", "demo_loss", "bc_pretrain_updates", "demo_margin", "demo_loss_weight", "dagger_rounds",
             "demonstration_winds")  # fmt: skip
ACTION_KEYS = ("action", "action_levels")
QUIET_KEYS = DEMO_KEYS + ACTION_KEYS  # written only where they differ from their defaults: older profile.yaml files stay as they were


class QMIXSection(_Section):
    """The learner's settings: the one place of their defaults and bounds. A profile's `qmix:`
    section is this; `rlhab.marl.QMIXConfig` is this plus a run's seed and device.

    The defaults are settings that learn within a practical CPU budget; the paper's values are
    noted where they differ (4 x 256 agent layers, lr 1e-6, raw rewards, epsilon decay over 2 M
    steps). decision_interval_steps defaults to 1, every step a decision, as on any PettingZoo
    env; the bundled profiles hold actions 10 steps.
    """

    mixer: named(MIXERS) = "qmix"
    agent_net: named(AGENT_NETS) = Field("mlp", description="mlp: the paper's network, one team size; set: teammates as a set, any team size (rlhab.marl.set_networks)")
    train_agents: tuple[int, int] | None = Field(None, description="[min, max] team size drawn per training episode (agent_net set only); None: the profile's agents")
    total_steps: int = Field(2_000_000, ge=1, le=STEPS_MAX, description="environment steps (one step of one episode)")
    lr: float = Field(5e-4, gt=0.0, le=1.0, description="paper: 1e-6")
    lr_end: float | None = Field(None, gt=0.0, le=1.0, description="learning rate reached after lr_decay_steps, linearly from lr; None: lr throughout")
    lr_decay_steps: int = Field(2_000_000, ge=1, le=STEPS_MAX, description="environment steps of the decay to lr_end (then lr_end stays)")
    batch_size: int = Field(128, ge=1, le=65_536, description="transitions per gradient update")
    buffer_size: int = Field(1_000_000, ge=1, le=10_000_000, description="transitions the replay holds (allocated up front)")
    gamma: float = Field(0.99, ge=0.0, le=1.0, description="discount per decision")
    decision_interval_steps: int = Field(1, ge=1, le=1000, description="steps an action is held (the bundled profiles: 10, like the baseline's reassign interval)")
    epsilon_start: float = Field(1.0, ge=0.0, le=1.0)
    epsilon_end: float = Field(0.05, ge=0.0, le=1.0)
    epsilon_decay_steps: int = Field(500_000, ge=1, le=STEPS_MAX, description="paper: 2 M")
    target_update_interval: int = Field(200, ge=1, le=STEPS_MAX, description="updates between hard target copies")
    tau: float = Field(0.0, ge=0.0, le=1.0, description="soft target update rate per update; 0 = hard copies")
    hidden_sizes: tuple[int, ...] = Field((128, 128), min_length=1, max_length=16, description="paper: [256, 256, 256, 256]")
    mixer_embed_dim: int = Field(64, ge=1, le=MAX_LAYER_WIDTH)
    hyper_activation: named(HYPER_ACTIVATIONS) = Field("relu", description="the qmix mixer's hypernetwork hidden activation: relu (the paper's), leaky_relu (slope 0.01) or elu")
    state_norm: named(STATE_NORMS) = Field("none", description="what the state (set: each balloon's block) goes through ahead of the qmix mixer's hypernetworks: none, layernorm (each state on its own mean and spread) or running (each value on its running mean and std over the training's states, clipped to +-5)")
    num_envs: int = Field(64, ge=1, le=65_536, description="episodes simulated in parallel")
    updates_per_env_step: float = Field(0.025, gt=0.0, le=64.0, description="gradient updates per environment step (one step of one episode), whatever num_envs is")
    grad_clip: float = Field(10.0, gt=0.0)
    learning_starts: int = Field(10_000, ge=0, le=STEPS_MAX)
    reward_scale: float = Field(0.01, gt=0.0, description="rewards are multiplied by this in the TD target (paper: 1)")
    eval_interval_steps: int = Field(100_000, ge=1, le=STEPS_MAX)
    eval_episodes: int = Field(16, ge=1, le=65_536)
    checkpoint_interval_steps: int = Field(100_000, ge=1, le=STEPS_MAX)
    log_interval_steps: int = Field(10_000, ge=1, le=STEPS_MAX, description="environment steps between metrics.csv rows")
    # learning from a controller (docs/demonstrations.md); at their defaults they are not written, so profile.yaml stays as it was
    demonstrations: named(DEMONSTRATIONS) = Field("none", description="the controller that flies episodes of the training seed into the replay before training: none, greedy or lookahead")
    demonstration_winds: named(DEMO_WINDS) = Field("forecast", description="the winds the demonstrating controller plans on: forecast (what every flown controller sees) or truth (the winds that move the balloons: a privileged expert for training; the policy still observes the forecast)")
    demonstration_episodes: int = Field(64, ge=1, le=65_536, description="episodes the demonstrating controller flies (all at once), kept in the replay for the whole run")
    demo_loss: named(DEMO_LOSSES) = Field("none", description="none, or margin: DQfD's large-margin loss on demonstration rows, per agent on its utilities before mixing")
    bc_pretrain_updates: int = Field(0, ge=0, le=10_000_000, description="behaviour-cloning updates before the first environment step: the margin loss alone on batches of demonstration rows")
    demo_margin: float = Field(0.8, gt=0.0, le=1000.0, description="the margin l(a_E, a) of every action a other than the demonstrated one (scaled Q units)")
    demo_loss_weight: float = Field(1.0, ge=0.0, le=1000.0, description="weight of the margin loss beside the TD loss")
    action: named(ACTIONS) = Field("move", description="what the policy's action is (rlhab.actions): move (descend, maintain or ascend, held for the decision) or level (a target altitude steered to at every step, or hold)")
    action_levels: int = Field(6, ge=2, le=64, description="action level: target altitudes evenly spanning the band (with a last action that holds)")
    dagger_rounds: int = Field(0, ge=0, le=64, description="DAgger rounds after the pre-training: the policy flies demonstration_episodes more episodes of the demonstration seed, the controller labels every decision, and bc_pretrain_updates more cloning updates run on all labelled rows")

    @field_validator("hidden_sizes")
    @classmethod
    def _hidden(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(h < 1 for h in v):
            raise ValueError("must be a list of positive layer widths")
        if any(h > MAX_LAYER_WIDTH for h in v):
            raise ValueError(f"layer widths are at most {MAX_LAYER_WIDTH:,}")
        return v

    @field_validator("hyper_activation", "state_norm")
    @classmethod
    def _hypernetworks(cls, v: str, info: ValidationInfo) -> str:
        mixer, hyper = info.data.get("mixer"), lambda m: m.hypernetworks
        if v != cls.model_fields[info.field_name].default and not MIXERS.holds(mixer, hyper):
            raise ValueError(f"needs qmix.mixer {MIXERS.either(hyper)} (mixer {mixer} has no hypernetworks)")
        return v

    @field_validator("demonstration_episodes", "demonstration_winds", "demo_loss", "bc_pretrain_updates")
    @classmethod
    def _demonstrated(cls, v, info: ValidationInfo):
        if v != cls.model_fields[info.field_name].default and not DEMONSTRATIONS.holds(info.data.get("demonstrations"), _on):
            raise ValueError(f"needs qmix.demonstrations {DEMONSTRATIONS.either(_on)} (there are no demonstrations to learn from)")
        return v

    @field_validator("demo_margin", "demo_loss_weight")
    @classmethod
    def _margin(cls, v, info: ValidationInfo):
        used = DEMO_LOSSES.holds(info.data.get("demo_loss"), _on) or (info.field_name == "demo_margin" and info.data.get("bc_pretrain_updates"))
        if v != cls.model_fields[info.field_name].default and not used:
            raise ValueError(f"needs qmix.demo_loss {DEMO_LOSSES.either(_on)}" + (" or qmix.bc_pretrain_updates" if info.field_name == "demo_margin" else ""))
        return v

    @field_validator("dagger_rounds")
    @classmethod
    def _dagger(cls, v: int, info: ValidationInfo) -> int:
        if v and not info.data.get("bc_pretrain_updates"):
            raise ValueError("needs qmix.bc_pretrain_updates above 0 (each round clones the controller's labels with that many updates)")
        return v

    @field_validator("action_levels")
    @classmethod
    def _levels(cls, v: int, info: ValidationInfo) -> int:
        if v != cls.model_fields["action_levels"].default and not ACTIONS.holds(info.data.get("action"), _targets):
            raise ValueError(f"needs qmix.action {ACTIONS.either(_targets)} (a move has no target altitudes)")
        return v

    @model_serializer(mode="wrap")
    def _no_demonstrations(self, handler):
        """The demonstration and action keys are written only where they differ from their defaults,
        so a run without them writes the profile.yaml (and run.json config) it always did."""
        data = handler(self)
        for key in QUIET_KEYS:
            if key in data and data[key] == type(self).model_fields[key].default:
                data.pop(key)
        return data

    def clone_rows(self, episode_steps: int) -> int:
        """Rows behaviour cloning learns from at the end: the demonstrations and every DAgger round's."""
        return self.demonstration_rows(episode_steps) * (1 + self.dagger_rounds)

    def demonstration_rows(self, episode_steps: int) -> int:
        """Replay rows the demonstrations take: one per decision of every demonstration episode."""
        return self.demonstration_episodes * (episode_steps // self.decision_interval_steps) if self.demonstrates() else 0

    def demonstrates(self) -> bool:
        """Whether a controller flies demonstrations into the replay (`qmix.demonstrations` is on)."""
        return DEMONSTRATIONS.entry(self.demonstrations).on

    @field_validator("train_agents")
    @classmethod
    def _team_range(cls, v: tuple[int, int] | None, info: ValidationInfo) -> tuple[int, int] | None:
        if v is not None and not (1 <= v[0] <= v[1] <= MAX_AGENTS):
            raise ValueError(f"must be [min, max] team sizes with 1 <= min <= max <= {MAX_AGENTS}")
        net, sized = info.data.get("agent_net"), lambda a: a.any_team_size
        if v is not None and not AGENT_NETS.holds(net, sized):
            raise ValueError(f"needs qmix.agent_net {AGENT_NETS.either(sized)} (an {net} network flies one team size)")
        return v
