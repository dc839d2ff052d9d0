"""The observation layouts (`rlhab.choices.LAYOUTS`): what each builds for an env, the trainer and a rollout.

An agent network reads one layout (`AgentNetKind.layout`): flat, the paper's vector per balloon
(`rlhab.observe`), or set, teammate slots with a mask for any team size (`rlhab.observe_set`).
Every env observes the flat way first (its team terms give the reward and the infos); a layout
then lays that observation out. Registered here per layout:

    bounds(profile, max_agents) -> (observation high, state high), lower bounds all 0
    relayer(view, profile)      -> (view now, flat Observed) -> what the agents see (obs, state)
    rollout_observation(profile) -> a rollout controller's `observe` (None: the flat obs as observed)
"""

from __future__ import annotations

from rlhab.choices import AGENT_NETS, LAYOUTS
from rlhab.observe import obs_high, state_high
from rlhab.observe_set import SetObservation, SetObserver, set_obs_high, set_state_high

LAYOUTS.provide("bounds", {
    "flat": lambda profile, max_agents: (obs_high(profile), state_high(profile)),
    "set": lambda profile, max_agents: (set_obs_high(profile, max_agents), set_state_high(profile, max_agents)),
})  # fmt: skip
LAYOUTS.provide("relayer", {
    "flat": lambda view, profile: _as_observed,
    "set": lambda view, profile: SetObserver(view, profile).layout,
})  # fmt: skip
LAYOUTS.provide("rollout_observation", {"flat": lambda profile: None, "set": SetObservation})


def _as_observed(now, flat):
    """The flat layout is the observation itself."""
    return flat


def layout_of(agent_net: str) -> str:
    """The layout `agent_net` reads (one UnknownChoice line for an unknown network)."""
    return AGENT_NETS.entry(agent_net).layout


def rollout_observation(agent_net: str, profile):
    """What a rollout controller flying an `agent_net` policy observes (`QMIXController`'s `observe`)."""
    return LAYOUTS.builder(layout_of(agent_net), "rollout_observation")(profile)


def generic_agent_nets() -> list[str]:
    """The agent networks that read what any PettingZoo env gives (`LayoutKind.generic`)."""
    return AGENT_NETS.names(lambda a: LAYOUTS[a.layout].generic)
