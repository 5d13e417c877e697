"""Test conditions of the validation: load and speed (ISO 9283 §6.5, §6.6), rated values.

A :class:`Condition` is a fraction of rated load and of rated speed; the standard's set
(:data:`STANDARD_CONDITIONS`) is 100 % load at 100 / 50 / 10 % speed and 10 % load at 100 %
speed. The rated values of the virtual cell: the built-in robots' rated payloads
(:data:`RATED_LOAD_KG`, manufacturers' data sheets) and "100 % speed" of a joint move.

Units: kg, rad/s, rad/s²; fractions 0..1.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Rated payload of the built-in robots, kg (manufacturers' data sheets).
RATED_LOAD_KG = {"ur10e": 12.5, "irb2600": 12.0, "kinova_gen3": 4.0}
#: "100 % speed" of the point-to-point moves in the virtual cell: joint speed, rad/s ...
RATED_JOINT_SPEED = 2.0
#: ... and joint acceleration, rad/s² (typical of a 10 kg-class arm's joint moves).
RATED_JOINT_ACCEL = 8.0


@dataclass(frozen=True)
class Condition:
    """A test condition: fraction of rated load and of rated speed (ISO 9283 §6.5, §6.6)."""

    load_fraction: float = 1.0
    speed_fraction: float = 1.0

    @property
    def label(self) -> str:
        return f"{self.load_fraction:.0%} load, {self.speed_fraction:.0%} speed"

    @property
    def key(self) -> str:
        return f"load{round(self.load_fraction * 100)}_speed{round(self.speed_fraction * 100)}"


#: The standard's conditions: 100 % load at 100/50/10 % speed, and 10 % load at 100 % speed.
STANDARD_CONDITIONS = (Condition(1.0, 1.0), Condition(1.0, 0.5), Condition(1.0, 0.1),
                       Condition(0.1, 1.0))
