"""Splitting a system into two subsystems by cutting one group of force elements.

=================  ==========================  ====================  ===========
split              upper subsystem             lower subsystem       cut group
=================  ==========================  ====================  ===========
``wheel_rail``     vehicle                     rail, sleepers        ``contact``
``rail_sleeper``   vehicle, rail               sleepers              ``railpad``
``sleeper_soil``   vehicle, rail, sleepers     soil                  ``ballast``
=================  ==========================  ====================  ===========

Coupling types name what each side *receives*: ``X-T`` means the upper subsystem receives
kinematics (X: it holds the cut elements, evaluates their force and sends it) and the lower
receives forces (T); ``T-X`` the reverse; ``X-X`` both receive kinematics and both hold a copy
of the cut elements (paper Eq. 6a–6b).

The split in three, ``wheel_rail+sleeper_soil`` (:data:`THREE`), cuts the contact and the
ballast together: vehicle | rail, sleepers | soil.  The coupling type is the contact's; the
ballast is held by the track (X) and the soil receives its forces (T), as in ``sleeper_soil``.
"""
from __future__ import annotations

from dataclasses import dataclass

SPLITS = {
    "wheel_rail": (("vehicle",), ("rail", "sleepers"), "contact"),
    "rail_sleeper": (("vehicle", "rail"), ("sleepers",), "railpad"),
    "sleeper_soil": (("vehicle", "rail", "sleepers"), ("soil",), "ballast"),
}
THREE = "wheel_rail+sleeper_soil"
SUBSYSTEMS = ("vehicle", "track", "soil")  # the split in three, in its Gauss-Seidel order
COUPLINGS = {"X-X": ("X", "X"), "X-T": ("X", "T"), "T-X": ("T", "X")}


@dataclass(frozen=True)
class Split:
    name: str
    upper_parts: tuple[str, ...]
    lower_parts: tuple[str, ...]
    group: str
    upper_role: str
    lower_role: str


def make_split(split: str, coupling: str) -> Split:
    """The two subsystems' parts and the role of the cut elements on each side (of the split
    in three, the contact's cut: vehicle | rail, sleepers)."""
    key = "wheel_rail" if split == THREE else split
    if key not in SPLITS:
        raise ValueError(f"split: unknown {split!r}; one of {sorted(SPLITS) + [THREE]}")
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling: unknown {coupling!r}; one of {sorted(COUPLINGS)}")
    upper, lower, group = SPLITS[key]
    ru, rl = COUPLINGS[coupling]
    return Split(split, upper, lower, group, ru, rl)
