"""The kit's three profiles, one frozen dataclass per stage.

* ``smoke``: tests and CI, seconds to minutes.
* ``cpu``: a full, honest run on a 2-core machine, in hours. The defaults serve this user.
* ``paper``: the paper's scale (a GPU for training, Ray for data and benchmark).

Notebooks take a ``profile`` parameter and read their stage's settings from here; any single
value can still be overridden from the notebook's parameters cell.
"""

from __future__ import annotations

from dataclasses import dataclass

from dgmap.errors import DgmapError

PROFILES = ("smoke", "cpu", "paper")


def _check(profile: str) -> str:
    if profile not in PROFILES:
        raise DgmapError(f"unknown profile {profile!r}: expected one of {', '.join(PROFILES)}")
    return profile


@dataclass(frozen=True)
class CollectProfile:
    """Expert data: kept demonstrations per kind, and where the work runs."""

    single: int
    """Single-arm demonstrations (the single-arm model's data), recovery episodes included."""
    dual: int
    """Dual-arm demonstrations (two streams each: the dual-arm model's data)."""
    multi: int
    """3-4 arm demonstrations, for the extended-data baseline only."""
    workers: int
    backend: str = "process"


COLLECT = {
    "smoke": CollectProfile(single=20, dual=8, multi=4, workers=1),
    # About 3000 + 3000 for the training issue, in minutes on 2 cores (README: figures).
    "cpu": CollectProfile(single=3000, dual=3000, multi=600, workers=2),
    # Ha et al. scale is hundreds of thousands of steps per kind: use a Ray cluster.
    "paper": CollectProfile(single=100_000, dual=100_000, multi=20_000, workers=32, backend="ray"),
}


def collect(profile: str) -> CollectProfile:
    return COLLECT[_check(profile)]
