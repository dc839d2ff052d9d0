"""Controllers: what flies the balloons in `rlhab.rollout`, each in its own module, by name.

A controller is built once (by its factory in `CONTROLLERS`) and then, for each batch of
episodes, `reset` and `act` once per step. It is handed a `rlhab.views.ForecastView` placed at
the current step and the agents' observations, nothing else: it cannot read the truth wind or
the episodes' pre-drawn noise. Adding a controller is its module plus one line in `CONTROLLERS`.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from rlhab.controllers.greedy import VoronoiController
from rlhab.controllers.lookahead import LookaheadController
from rlhab.controllers.policy import QMIXController
from rlhab.errors import RlhabError
from rlhab.observe import Observed
from rlhab.views import ForecastView


class Controller(Protocol):
    """What `rollout` flies. `extras` are per-step [E, A] arrays recorded beside the actions;
    `name` is written into run folders; an optional `fingerprint` keys resumed batches."""

    name: str

    def reset(self, view: ForecastView, observed: Observed) -> None: ...

    def act(self, view: ForecastView, observed: Observed) -> np.ndarray: ...

    def extras(self) -> dict[str, np.ndarray]: ...


# name -> factory; each documents its arguments (greedy, lookahead: the profile; qmix: a policy and its fingerprint)
CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "greedy": VoronoiController,
    "lookahead": LookaheadController,
    "qmix": QMIXController,
}


def make_controller(name: str, *args, **kwargs) -> Controller:
    """The controller registered as `name`, built with its factory's arguments."""
    if name not in CONTROLLERS:
        raise RlhabError(f"controller {name!r} is not known (allowed: {', '.join(CONTROLLERS)})")
    return CONTROLLERS[name](*args, **kwargs)


__all__ = ["CONTROLLERS", "Controller", "LookaheadController", "QMIXController", "VoronoiController", "make_controller"]
