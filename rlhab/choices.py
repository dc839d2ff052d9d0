"""Every named choice a profile or a caller makes, one registry each: the names and what each one is.

A registry is a plain dict, name -> entry, that refuses an unknown name in one line listing the
allowed ones. An entry holds what other code asks about a choice (a mixer has hypernetworks, an
agent network reads the set layout, a controller re-plans every so many steps), so no code
outside a registry compares a choice's name with a string.

Why the names live here, in the lowest layer: the profile (`rlhab.profile`, layer 1) validates
each choice against its registry, but what builds a choice -- a torch network, a vectorised env,
a controller -- lives in higher layers that import the profile. So an entry here holds its
properties only, and the module that builds the choices registers its builders into the
registry when it is imported (`Registry.provide`: `rlhab.controllers` its controllers,
`rlhab.layouts` the observation layouts, `rlhab.marl.networks` and `rlhab.marl.set_networks` the
networks, `rlhab.marl.set_vec` the batched training envs). Code that asks for a builder
(`Registry.builder`) imports that module, so the builder is always there.

Adding a choice is its entry here plus its builder in the module that provides them (a
provider must name every entry, so a missing builder fails at import, not in a run).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, TypeVar

from rlhab.errors import RlhabError

T = TypeVar("T")


class UnknownChoice(RlhabError, ValueError):
    """A name that is not in its registry (a ValueError too, as the env's arguments always raised)."""


class Registry(dict[str, T]):
    """name -> entry of one kind of choice (`what`, e.g. "mixer"); `param` is the setting that names it."""

    def __init__(self, what: str, entries: dict[str, T], param: str | None = None):
        super().__init__(entries)
        self.what, self.param = what, param or what
        self.builders: dict[str, dict[str, Callable]] = {}  # role -> name -> builder

    def names(self, test: Callable[[T], bool] | None = None) -> list[str]:
        """The names whose entries pass `test` (all without one), in registry order."""
        return [name for name, entry in self.items() if test is None or test(entry)]

    def holds(self, name: object, test: Callable[[T], bool]) -> bool:
        """Whether `name` is a name whose entry passes `test` (False for anything else, e.g. None)."""
        return isinstance(name, str) and name in self and test(self[name])

    def either(self, test: Callable[[T], bool]) -> str:
        """The names passing `test` as a message says them: ``greedy or lookahead``."""
        return " or ".join(self.names(test))

    def entry(self, name: str, test: Callable[[T], bool] | None = None) -> T:
        """The entry `name`, or UnknownChoice: ``mixer 'sum' is not known (allowed: qmix, vdn, none)``."""
        allowed = self.names(test)
        if not isinstance(name, str) or name not in allowed:
            raise UnknownChoice(f"{self.what} {name!r} is not known (allowed: {', '.join(allowed)})", param=self.param)
        return self[name]

    def check(self, name: str, test: Callable[[T], bool] | None = None) -> str:
        """`name` if it is a name (passing `test`); a profile field's validator, so the message
        leaves the key and value to the profile's own line: ``unknown mixer (allowed: ...)``."""
        allowed = self.names(test)
        if name not in allowed:
            why = f"{self.what} {name} cannot be used here" if name in self else f"unknown {self.what}"
            raise ValueError(f"{why} (allowed: {', '.join(allowed)})")
        return name

    def checker(self, test: Callable[[T], bool] | None = None) -> Callable[[str], str]:
        """`check` as a one-argument validator (pydantic's AfterValidator)."""
        return lambda name: self.check(name, test)

    def provide(self, role: str, builders: dict[str, Callable]) -> dict[str, Callable]:
        """Register one builder per name for `role`; returns the same dict, which stays the one
        the registry reads (a test may swap a builder in it)."""
        if set(builders) != set(self):
            raise RuntimeError(f"{self.what} builders for {role}: {sorted(builders)} given, one for each of {list(self)} needed")
        self.builders[role] = builders
        return builders

    def builder(self, name: str, role: str) -> Callable:
        """The builder of `name` for `role` (the providing module is imported by the caller)."""
        self.entry(name)
        return self.builders[role][name]


# ---- the entries -----------------------------------------------------------------------------
@dataclass(frozen=True)
class LayoutKind:
    generic: bool  # what any PettingZoo env gives: a Box observation per agent and a state vector


@dataclass(frozen=True)
class AgentNetKind:
    layout: str  # the observation layout it reads (a name of `LAYOUTS`)
    any_team_size: bool  # one network flies any team size (`qmix.train_agents`, evaluation overrides)


@dataclass(frozen=True)
class MixerKind:
    hypernetworks: bool  # its weights come from hypernetworks of the state (`qmix.hyper_activation`, `qmix.state_norm`)


@dataclass(frozen=True)
class ActivationKind:
    negative: bool  # its outputs may be negative (a masked max must then leave absent slots out)


@dataclass(frozen=True)
class ControllerKind:
    from_profile: bool  # built from the profile alone (it can fly `rlhab baseline` and demonstrations)
    replan_key: str | None = None  # the profile key of the steps between its decisions, where it has one


@dataclass(frozen=True)
class AlgorithmKind:
    native: bool  # rlhab's own learner (`rlhab.marl`); the others run through BenchMARL (`rlhab.integrations`)


@dataclass(frozen=True)
class ActionKind:
    targets: bool  # the action is a target altitude (qmix.action_levels of them), not the simulator's move


@dataclass(frozen=True)
class Switch:
    """A setting whose names are off, or one way of doing it (demonstrations: the controller of that name)."""

    on: bool


# the observation layouts (`rlhab.layouts` builds them; `rlhab.marl.set_vec` registers their batched training envs)
LAYOUTS: Registry[LayoutKind] = Registry("layout", {
    "flat": LayoutKind(generic=True),  # the paper's: one vector per balloon for one team size (`rlhab.observe`)
    "set": LayoutKind(generic=False),  # teammate slots with a mask, any team size (`rlhab.observe_set`)
})  # fmt: skip
AGENT_NETS: Registry[AgentNetKind] = Registry("agent_net", {
    "mlp": AgentNetKind(layout="flat", any_team_size=False),  # the paper's network, one team size
    "set": AgentNetKind(layout="set", any_team_size=True),  # teammates as a set (rlhab.marl.set_networks)
})  # fmt: skip
MIXERS: Registry[MixerKind] = Registry("mixer", {"qmix": MixerKind(True), "vdn": MixerKind(False), "none": MixerKind(False)})
HYPER_ACTIVATIONS: Registry[ActivationKind] = Registry(
    "hyper_activation", {"relu": ActivationKind(False), "leaky_relu": ActivationKind(True), "elu": ActivationKind(True)}
)
STATE_NORMS: Registry[str] = Registry("state_norm", {  # what the state goes through ahead of the hypernetworks
    "none": "the state as it is",
    "layernorm": "each state on its own mean and spread",
    "running": "each value on its running mean and std over the training's states",
})  # fmt: skip
CONTROLLER_KINDS: Registry[ControllerKind] = Registry("controller", {
    "greedy": ControllerKind(from_profile=True, replan_key="baseline.reassign_interval_steps"),
    "lookahead": ControllerKind(from_profile=True, replan_key="baseline.lookahead.replan_interval_steps"),
    "qmix": ControllerKind(from_profile=False),  # flies a trained policy
})  # fmt: skip
# the name run folders record for a controller, where it is not its own: greedy is recorded as "baseline", as
# 0.2.0 wrote it, because the report reads run folders by that name (its tables, `rlhab report --compare baseline`)
RECORDED_NAMES = {"greedy": "baseline"}
DEMONSTRATIONS: Registry[Switch] = Registry("demonstrations", {
    "none": Switch(False), **{name: Switch(True) for name in CONTROLLER_KINDS.names(lambda c: c.from_profile)},
})  # fmt: skip
# `rlhab train --algorithm`: rlhab's QMIX, or one of BenchMARL's for discrete actions (`rlhab.integrations.benchmarl_run`),
# named here so the CLI refuses an unknown one without importing benchmarl
ALGORITHMS: Registry[AlgorithmKind] = Registry("algorithm", {
    "qmix": AlgorithmKind(native=True),
    **{name: AlgorithmKind(native=False) for name in ("mappo", "ippo", "masac", "isac", "qmix-benchmarl", "vdn-benchmarl", "iql-benchmarl")},
})  # fmt: skip
DEMO_LOSSES: Registry[Switch] = Registry("demo_loss", {"none": Switch(False), "margin": Switch(True)})
# the winds the demonstrating controller plans on: the forecast (what every flown controller sees), or the truth
# that moves the balloons (a privileged expert, possible in training only: the policy still observes the forecast)
DEMO_WINDS: Registry[Switch] = Registry("demonstration_winds", {"forecast": Switch(False), "truth": Switch(True)})
# what a learned policy's action means (`rlhab.actions` builds them): a move held for the decision (the paper's),
# or a target altitude the balloon steers to at every simulator step, as greedy and lookahead do
ACTIONS: Registry[ActionKind] = Registry("action", {
    "move": ActionKind(targets=False),  # descend, maintain or ascend, held for the decision
    "level": ActionKind(targets=True),  # one of qmix.action_levels target altitudes, or hold the altitude the decision starts at
})  # fmt: skip


def recorded_name(controller: str) -> str:
    """The name run folders record for `controller` (`RECORDED_NAMES`)."""
    return RECORDED_NAMES.get(controller, controller)

