"""Controllers: what flies the balloons in `rlhab.rollout`, each in its own module, by name.

A controller is built once (by its factory in `CONTROLLERS`) and then, for each batch of
episodes, `reset` and `act` once per step. It is handed a `rlhab.views.ForecastView` placed at
the current step and the agents' observations, nothing else: it cannot read the truth wind or
the episodes' pre-drawn noise. Adding a controller is its module, its entry in
`rlhab.choices.CONTROLLER_KINDS` (where the profile checks `baseline.controller` and
`qmix.demonstrations`: the registry's names sit below the profile) and one line in `CONTROLLERS`.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from rlhab.controllers.greedy import VoronoiController
from rlhab.controllers.lookahead import LookaheadController
from rlhab.choices import CONTROLLER_KINDS
from rlhab.controllers.learned import QMIXController
from rlhab.observe import Observed
from rlhab.views import ForecastView


class Controller(Protocol):
    """What `rollout` flies. `extras` are per-step [E, A] arrays recorded beside the actions;
    `name` is written into run folders; an optional `fingerprint` keys resumed batches."""

    name: str

    def reset(self, view: ForecastView, observed: Observed) -> None: ...

    def act(self, view: ForecastView, observed: Observed) -> np.ndarray: ...

    def extras(self) -> dict[str, np.ndarray]: ...


# name -> factory, registered into CONTROLLER_KINDS; each documents its arguments (greedy, lookahead: the
# profile; qmix: a policy and its fingerprint)
CONTROLLERS: dict[str, Callable[..., Controller]] = CONTROLLER_KINDS.provide("factory", {
    "greedy": VoronoiController,
    "lookahead": LookaheadController,
    "qmix": QMIXController,
})  # fmt: skip


def make_controller(name: str, *args, **kwargs) -> Controller:
    """The controller registered as `name`, built with its factory's arguments."""
    return CONTROLLER_KINDS.builder(name, "factory")(*args, **kwargs)


__all__ = ["CONTROLLERS", "CONTROLLER_KINDS", "Controller", "LookaheadController", "QMIXController", "VoronoiController", "make_controller"]
