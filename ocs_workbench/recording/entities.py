"""The one table of the recording's entities: path, archetype, rate and content.

``<plot>`` stands for each series plot an alarm kind is marked on (``plot`` of
:data:`~ocs_workbench.detect.kinds.KINDS`). Rates: ``shape_hz``, ``vehicle_hz`` and the cell
steps are :class:`~.data.RecordingOptions`; "full rate" is every row; "static" is logged once.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["ENTITIES", "Entity", "entity_for"]


@dataclass(frozen=True)
class Entity:
    """One entity (or a family of them, ``<plot>``/``*`` in the path) of the recording."""

    path: str
    archetype: str
    rate: str
    content: str


ENTITIES: tuple[Entity, ...] = (
    Entity("strip/head", "LineStrips2D, Points2D, Arrows2D", "shape_hz; full rate around alarms",
           "frame (spring-base) line and fitted strip underside, measured underside at the lasers, "
           "contact force (arrow ending at the contact point)"),
    Entity("strip/contact", "Points2D", "shape_hz; full rate around alarms", "the contact point on the strip"),
    Entity("series/force/contact", "SeriesLines (Scalars)", "one cell per chainage step",
           "wide-band min, wide-band max, 0–20 Hz mean per cell, N (MinMax aggregation)"),
    Entity("series/force/detail", "SeriesLines (Scalars)", "full rate around alarms", "wide-band force, N"),
    Entity("series/accel/max", "SeriesLines (Scalars)", "one cell per chainage step",
           "largest strip acceleration, max per cell, m/s² (MinMax aggregation)"),
    Entity("series/accel/detail", "SeriesLines (Scalars)", "full rate around alarms", "the same, m/s²"),
    Entity("series/stagger/position", "SeriesLines (Scalars)", "one cell per chainage step",
           "contact position across the strip (stagger), m"),
    Entity("series/height/wire", "SeriesLines (Scalars)", "one cell per chainage step", "contact-wire height, m"),
    Entity("series/speed/speed", "SeriesLines (Scalars)", "vehicle_hz", "vehicle speed, km/h"),
    Entity("series/<plot>/limits", "SeriesLines (Scalars)", "block ends", "the ``[detection]`` thresholds as lines"),
    Entity("series/<plot>/alarms", "SeriesPoints (Scalars)", "one per alarm, at its peak",
           "alarms as markers on their series"),
    Entity("log/alarms", "TextLog", "one per event, at its peak", "alarm events, level from the severity"),
    Entity("log/quality", "TextLog", "one per event, at its peak", "data-quality events"),
    Entity("plan/track", "LineStrips2D", "static, at close", "the track line along chainage"),
    Entity("plan/stagger", "LineStrips2D", "static, at close", "the stagger zig-zag (× plan_scale)"),
    Entity("plan/masts", "Points2D", "static", "masts with their ids"),
    Entity("plan/masts/ticks", "LineStrips2D", "static", "a tick across the track at each mast"),
    Entity("plan/alarms", "Points2D", "static, at close", "alarms at their places, coloured by severity"),
    Entity("plan/vehicle", "Points2D", "vehicle_hz", "the vehicle's place"),
    Entity("__properties/*", "recording properties", "static", "run, config, recording, provenance"),
)  # fmt: skip


def entity_for(path: str) -> Entity | None:
    """The row describing entity ``path`` (``/`` prefix allowed), or None when none does."""
    path = path.lstrip("/")
    for e in ENTITIES:
        pattern = "^" + re.escape(e.path).replace(re.escape("<plot>"), "[a-z]+").replace(re.escape("*"), "[a-z_]+")
        if re.match(pattern + "$", path):
            return e
    return None
