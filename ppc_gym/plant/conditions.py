"""Plant conditions drawn at random: what a tuner simulates when it tunes for robustness.

A `RandomisedPlant` is a distribution over `PlantOptions`; `draw(*seed)` gives one plant, the same for the
same seed words on any machine (numpy's SeedSequence), so a search that draws one per trial from
(its seed, the trial's number) samples what it sampled before, whatever the load or the worker order.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ppc_gym.plant.sim import MAX_COMMAND_DELAY, PlantOptions


@dataclass(frozen=True)
class RandomisedPlant:
    """Each field an interval (low, high) drawn uniformly, `command_delay` a set of periods drawn evenly.

    The defaults (Baxter's arm) reach half-way from the ideal plant towards the comparison's held-out
    conditions, so that those stay outside what is tuned on (the one-step delay aside, which a
    delay-aware tuning draws in half of its runs): link masses +-10 % (held out: +-20 %), joint damping
    up to 1.05 N m s/rad (the model's 0.7; held out 1.4), dry friction up to 0.5 N m (held out 1.0),
    armature 0.01-0.02 kg m^2 (held out 0.03), encoder noise up to half the held-out noise, and a
    command delay of 0 or 1 period (held out: 2).
    """

    command_delay: tuple[int, ...] = (0, 1)
    link_mass_scale: tuple[float, float] = (0.9, 1.1)
    damping: tuple[float, float] = (0.7, 1.05)
    frictionloss: tuple[float, float] = (0.0, 0.5)
    armature: tuple[float, float] = (0.01, 0.02)
    q_noise_std: tuple[float, float] = (0.0, 1e-4)
    dq_noise_std: tuple[float, float] = (0.0, 2.5e-3)

    def __post_init__(self):
        delays = tuple(self.command_delay)
        if not delays or any(not (isinstance(d, (int, np.integer)) and 0 <= d <= MAX_COMMAND_DELAY) for d in delays):
            raise ValueError(
                f"command_delay must list whole numbers of control periods in [0, {MAX_COMMAND_DELAY}], "
                f"got {self.command_delay!r}"
            )
        object.__setattr__(self, "command_delay", tuple(int(d) for d in delays))
        for name in self._intervals():
            low, high = (float(x) for x in getattr(self, name))
            if not low <= high:
                raise ValueError(f"{name} must be an interval (low, high) with low <= high, got {getattr(self, name)}")
            object.__setattr__(self, name, (low, high))
        self.draw(0)  # an interval outside what PlantOptions accepts is an error here, not in a search

    @classmethod
    def _intervals(cls) -> list[str]:
        return [f.name for f in fields(cls) if f.name != "command_delay"]

    def draw(self, *seed: int) -> PlantOptions:
        """One plant of the distribution, decided by the seed words alone."""
        rng = np.random.default_rng([int(s) for s in seed])
        delay = self.command_delay[int(rng.integers(len(self.command_delay)))]
        drawn = {name: float(rng.uniform(*getattr(self, name))) for name in self._intervals()}
        return PlantOptions(command_delay=delay, **drawn)

    def record(self) -> dict:
        """A JSON-able record that `from_record` reads back."""
        return {"randomised": asdict(self)}

    @staticmethod
    def from_record(record: dict | None):
        """PlantOptions, a RandomisedPlant or None from a record of either (or None)."""
        if record is None:
            return None
        if "randomised" in record:
            return RandomisedPlant(**{k: tuple(v) for k, v in record["randomised"].items()})
        return PlantOptions(**record)


def options_record(options) -> dict | None:
    """The record of PlantOptions, a RandomisedPlant or None (RandomisedPlant.from_record reads it)."""
    if options is None:
        return None
    return options.record() if isinstance(options, RandomisedPlant) else asdict(options)


def plant_for_run(options, *seed: int) -> PlantOptions | None:
    """The plant one run simulates: the options themselves, or a draw from a RandomisedPlant."""
    return options.draw(*seed) if isinstance(options, RandomisedPlant) else options
