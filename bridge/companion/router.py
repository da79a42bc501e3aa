"""Routing decisions between the GCS link and the autopilot link, as mavlink-router makes them.

Every message is forwarded unchanged (system/component ids, sequence numbers and signatures
kept) to the other links; a targeted one only to the links on which its target system (and
component) has been seen, falling back to all other links while the target is unknown. A
message never goes back out on the link it came in on. A (system, component) first seen on one
link and then arriving on another is a loop (or a second path) and dropped, and so is anything
carrying our own ids from outside. Messages for us (our system and component, or broadcast)
are also handed to us; ``intercept`` message ids from the GCS are for us only (``--listen``).

    Router(own).route(link, sysid, compid, msgid, target) -> Route(links, local)
"""

from __future__ import annotations

from collections import Counter
from enum import Enum
from typing import NamedTuple


class LinkId(Enum):
    """The two links the companion sits between."""

    AUTOPILOT = "autopilot"
    GCS = "gcs"


class Route(NamedTuple):
    """Where one message goes: the links to forward to, and whether we handle it."""

    links: tuple[LinkId, ...]
    local: bool
    dropped: str = ""            # why nothing forwarded ("" when routed normally)


class Target(NamedTuple):
    """A message's target_system / target_component (0 = broadcast; None = untargeted)."""

    system: int | None = None
    component: int | None = None


UNTARGETED = Target()


class Router:
    """Learns which link each (system, component) lives on and routes by it."""

    def __init__(self, own: tuple[int, int], links: tuple[LinkId, ...] = tuple(LinkId),
                 intercept: frozenset[int] = frozenset()) -> None:
        self.own = own
        self.links = links
        self.intercept = intercept
        self.seen: dict[tuple[int, int], LinkId] = {}
        self.counts: Counter[str] = Counter()

    def route(self, link: LinkId, sysid: int, compid: int, msgid: int,
              target: Target = UNTARGETED) -> Route:
        """Decide where a message that arrived on ``link`` from ``sysid``/``compid`` goes."""
        src = (sysid, compid)
        if src == self.own:
            return self._drop("own ids from outside (loop)")
        home = self.seen.setdefault(src, link)
        if home is not link:
            return self._drop(f"{sysid}/{compid} lives on the {home.value} link (loop)")
        others = tuple(lk for lk in self.links if lk is not link)
        if link is LinkId.GCS and msgid in self.intercept:
            self.counts["intercepted"] += 1
            return Route((), True)
        ts, tc = target
        if ts is None or ts == 0:
            self.counts["broadcast"] += 1
            return Route(others, True)
        for_us = ts == self.own[0] and tc in (0, None, self.own[1])
        if for_us and tc == self.own[1]:
            self.counts["local"] += 1
            return Route((), True)
        dest = tuple(lk for lk in others if self._has(lk, ts, tc))
        if not dest:
            dest = others               # target not seen yet: everyone else may know it
        self.counts["targeted"] += 1
        return Route(dest, for_us)

    def _has(self, link: LinkId, system: int, component: int | None) -> bool:
        return any(lk is link and s == system and (not component or c == component)
                   for (s, c), lk in self.seen.items())

    def _drop(self, why: str) -> Route:
        self.counts["dropped"] += 1
        return Route((), False, why)


def target_of(msg: object) -> Target:
    """The target fields of a pymavlink message (``UNTARGETED`` when it has none)."""
    system = getattr(msg, "target_system", None)
    component = getattr(msg, "target_component", None)
    return Target(system if isinstance(system, int) else None,
                  component if isinstance(component, int) else None)
