"""Surrogate safety measures: SUMO's SSM device, its options and its conflicts.

Every car of a SUMO env carries SUMO's SSM device when the env's ``ssm`` option
is on. SUMO logs an *encounter* as a conflict once one of its measures crosses
its threshold: time to collision (TTC) below ``ttc`` s, post-encroachment time
(PET) below ``pet`` s, or deceleration rate to avoid a crash (DRAC) above
``drac`` m/s^2 (SUMO's defaults 3 s, 2 s, 3 m/s^2). Each conflict has its two
cars, begin and end time, and for each measure its extreme value with the time
and position where it occurred.

SUMO writes the conflicts to an XML file that is complete only when the
simulation ends, so an env reloads SUMO at the end of each episode and reads the
file of the simulation that just ended (:class:`imanet_sumo.sumo_sim.SumoSim`
alternates between two files, so a reload never overwrites the one being read).

SUMO logs each encounter once from each car's side (ego and foe swapped). The
two records of one pair whose time spans overlap are merged here into one
conflict: the lower TTC and PET, the higher DRAC, the earlier begin and later end.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from gridworld.core import check_float

MEASURES = ("TTC", "DRAC", "PET")


def encounter_kind(code: float) -> str:
    """SUMO's encounter type code, in words: following, merging, crossing, collision (or other)."""
    if math.isnan(code):
        return ""
    code = int(code)
    if code in (1, 2, 3, 18):
        return "following"
    if code in (5, 6, 7, 8, 19):
        return "merging"
    if 9 <= code <= 17:
        return "crossing"
    if code == 111:
        return "collision"
    return "other"


@dataclass(frozen=True)
class SsmSettings:
    """Thresholds of a conflict (SUMO's defaults) and how far a car looks for foes.

    Attributes:
        ttc: a conflict when the time to collision drops below this (s).
        pet: ... or the post-encroachment time is below this (s).
        drac: ... or the deceleration rate to avoid a crash exceeds this (m/s^2).
        range: metres within which a car's device looks for foes (SUMO's default 50).
    """

    ttc: float = 3.0
    pet: float = 2.0
    drac: float = 3.0
    range: float = 50.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "ttc", check_float("ssm_ttc", self.ttc, 0.0, 1e3))
        object.__setattr__(self, "pet", check_float("ssm_pet", self.pet, 0.0, 1e3))
        object.__setattr__(self, "drac", check_float("ssm_drac", self.drac, 0.0, 1e3))
        object.__setattr__(self, "range", check_float("ssm_range", self.range, 1.0, 1e4))

    def options(self, output_file: str | Path) -> list[str]:
        """SUMO options that put the device on every car and write to ``output_file``."""
        return [
            "--device.ssm.probability", "1",
            "--device.ssm.deterministic", "true",  # equip without drawing a random number
            "--device.ssm.measures", " ".join(MEASURES),
            "--device.ssm.thresholds", f"{self.ttc!r} {self.drac!r} {self.pet!r}",
            "--device.ssm.range", repr(self.range),
            "--device.ssm.write-positions", "true",
            "--device.ssm.file", str(output_file),
        ]


@dataclass
class Conflict:
    """One conflict between two cars, as SUMO logged it (SUMO ids and times).

    Measures that SUMO could not compute (no crossing paths for PET, no closing
    speed for TTC) are NaN. ``x, y`` are where the conflict was most critical
    (lowest TTC, else PET, else highest DRAC); ``kind`` SUMO's encounter type there.
    """

    ego: str
    foe: str
    begin: float
    end: float
    min_ttc: float
    ttc_time: float
    max_drac: float
    drac_time: float
    pet: float
    pet_time: float
    x: float
    y: float
    kind: str = ""


def _num(text: str | None) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan  # SUMO writes "NA"


def _measure(el: ET.Element, tag: str) -> tuple[float, float, float, float, str]:
    """``(value, time, x, y, kind)`` of one measure element (NaN where absent)."""
    m = el.find(tag)
    if m is None:
        return math.nan, math.nan, math.nan, math.nan, ""
    pos = (m.get("position") or "").split(",")
    x, y = (_num(pos[0]), _num(pos[1])) if len(pos) == 2 else (math.nan, math.nan)
    return _num(m.get("value")), _num(m.get("time")), x, y, encounter_kind(_num(m.get("type")))


def _record(el: ET.Element) -> Conflict:
    ttc, ttc_t, tx, ty, tk = _measure(el, "minTTC")
    drac, drac_t, dx, dy, dk = _measure(el, "maxDRAC")
    pet, pet_t, px, py, pk = _measure(el, "PET")
    # Where the conflict was: at its lowest TTC, else where PET was measured, else at the highest DRAC.
    x, y, kind = next(((x, y, k) for x, y, k in ((tx, ty, tk), (px, py, pk), (dx, dy, dk)) if not math.isnan(x)),
                      (math.nan, math.nan, ""))
    return Conflict(el.get("ego", ""), el.get("foe", ""), _num(el.get("begin")), _num(el.get("end")),
                    ttc, ttc_t, drac, drac_t, pet, pet_t, x, y, kind)


def _lower(a: float, b: float) -> bool:
    """``a`` is a more critical low-is-bad value than ``b`` (NaN is no value)."""
    return not math.isnan(a) and (math.isnan(b) or a < b)


def _merge(a: Conflict, b: Conflict) -> Conflict:
    """One conflict from the two sides' records of one encounter."""
    out = Conflict(**vars(a))
    out.begin, out.end = min(a.begin, b.begin), max(a.end, b.end)
    if _lower(b.min_ttc, a.min_ttc):
        out.min_ttc, out.ttc_time, out.x, out.y, out.kind = b.min_ttc, b.ttc_time, b.x, b.y, b.kind
    if _lower(b.pet, a.pet):
        out.pet, out.pet_time = b.pet, b.pet_time
    if _lower(-b.max_drac, -a.max_drac):
        out.max_drac, out.drac_time = b.max_drac, b.drac_time
    if math.isnan(out.x) and not math.isnan(b.x):
        out.x, out.y, out.kind = b.x, b.y, b.kind
    return out


def read_conflicts(path: str | Path) -> list[Conflict]:
    """The conflicts of a complete SSM output file, one per encounter, ordered by begin time.

    Raises:
        ValueError: the file is not a complete SSM log (SUMO still writing it, or corrupt).
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as err:
        raise ValueError(f"SSM output {path} cannot be read: {err}") from None
    merged: list[Conflict] = []
    open_by_pair: dict[frozenset, list[int]] = {}
    for el in root.iter("conflict"):
        rec = _record(el)
        pair = frozenset((rec.ego, rec.foe))
        for k in open_by_pair.get(pair, []):
            other = merged[k]
            if rec.begin <= other.end and other.begin <= rec.end:  # the same encounter, seen from the other car
                merged[k] = _merge(other, rec)
                break
        else:
            open_by_pair.setdefault(pair, []).append(len(merged))
            merged.append(rec)
    merged.sort(key=lambda c: (c.begin, c.ego, c.foe))
    return merged
