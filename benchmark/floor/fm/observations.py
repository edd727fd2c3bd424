"""What the critic stand-in says it saw: an episode's tracks (``benchmark/floor/fm/vision.py``)
turned into plain observations, one sentence each, and the scene sentence a critic prompt
states (``describe``).

The sentences use only what the frames show: where the mover ended relative to the target
and each wall (above/below/left/right in the image, at/near/far against the target's apparent
size), whether it turned back, whether an object rose, moved, changed shape in place or a
signal appeared, and what was not seen when. The per-task detectors and what they cannot see
are in ``benchmark/floor/fm/vision.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from benchmark.floor.fm.vision import (
    Palette,
    Sighting,
    Track,
    WallLine,
    decode,
    track_colour,
    wall_lines,
)


@dataclass(frozen=True)
class Observation:
    """Everything the critic saw in one episode's frames."""

    size: tuple[int, int]
    """(width, height) of the frames."""
    tracks: dict[str, Track]
    walls: tuple[WallLine, ...] = ()
    """The obstacle's straight lines (horizontal first), if the palette has an obstacle."""
    facts: tuple[str, ...] = ()
    """The plain observations, one sentence each, in a fixed order."""


def observe(frames: Sequence[bytes], palette: Palette) -> Observation:
    """Returns what the frames show of ``palette``'s objects."""
    if not frames:
        raise ValueError("no frames to look at")
    images = [decode(f) for f in frames]
    h, w = images[0].shape[:2]
    if any(im.shape[:2] != (h, w) for im in images):
        raise ValueError(f"the frames differ in size: {[im.shape[1::-1] for im in images]}")
    tracks: dict[str, Track] = {}
    for c in palette.colours:
        if c.name != palette.obstacle:
            tracks[c.name] = track_colour(images, c, tracks[c.below] if c.below else None)
    walls: tuple[WallLine, ...] = ()
    if palette.obstacle is not None:
        walls = wall_lines(images, palette.colour(palette.obstacle))
    obs = Observation((w, h), tracks, walls)
    return Observation((w, h), tracks, walls, tuple(_facts(obs, palette)))


def _where(a: tuple[float, float], b: tuple[float, float], slack: float) -> str:
    """Returns where ``a`` is relative to ``b`` in the image ("above and left of")."""
    parts = [names[d > 0] for d, names in ((a[1] - b[1], ("above", "below")),
                                           (a[0] - b[0], ("left of", "right of")))
             if abs(d) > slack]
    return " and ".join(parts) if parts else "on"


def _dist(a: Sighting, b: Sighting) -> float:
    return float(np.hypot(a.centroid[0] - b.centroid[0], a.centroid[1] - b.centroid[1]))


def _scale(obs: Observation, palette: Palette) -> float:
    """Returns the scene's length unit in pixels: the target's apparent size, at least 1/20
    of the frame (a goal marker a few pixels wide would make every miss "far")."""
    unit = max(obs.size) / 20.0
    track = obs.tracks.get(palette.target) if palette.target else None
    first = track.first() if track else None
    if first is not None:
        x0, y0, x1, y1 = first.bbox
        unit = max(unit, float(x1 - x0 + 1), float(y1 - y0 + 1))
    return unit


def _facts(obs: Observation, palette: Palette) -> list[str]:
    """Returns the observations as sentences, in a fixed order."""
    facts = []
    n = max((len(t.sightings) for t in obs.tracks.values()), default=0)
    scale = _scale(obs, palette)
    for name, track in obs.tracks.items():
        missing = [i for i in range(n) if track.sightings[i] is None]
        if name in palette.signals:
            facts.append(_signal_fact(name, track.seen(), n))
        elif len(missing) == n:
            facts.append(f"the {name} is not visible in any frame")
        elif missing:
            facts.append(f"the {name} is not visible in {_frames(missing)}")
    facts += _mover_facts(obs, palette, scale)
    for name in palette.objects:
        facts += _object_facts(obs, palette, name, scale)
    return facts


def _signal_fact(name: str, seen: list[int], n: int) -> str:
    """Says when a signal (a glow) was seen: its appearing is what matters."""
    if not seen:
        return f"the {name} never appeared"
    if len(seen) == n:
        return f"the {name} was there in every frame"
    if seen == list(range(seen[0], n)):
        return f"the {name} appeared in frame {seen[0]} and stayed"
    return f"the {name} was seen only in {_frames(seen)}"


def _frames(idx: list[int]) -> str:
    return f"frame{'s' if len(idx) > 1 else ''} {', '.join(str(i) for i in idx)}"


def _mover_facts(obs: Observation, palette: Palette, scale: float) -> list[str]:
    mover = obs.tracks.get(palette.mover)
    first, last = (mover.first(), mover.last()) if mover else (None, None)
    if mover is None or first is None or last is None:
        return []
    out = []
    moved = _dist(first, last)
    path = [s for s in mover.sightings if s is not None]
    travel = sum(_dist(a, b) for a, b in zip(path, path[1:]))
    if travel < 0.5 * scale:
        out.append(f"the {palette.mover} barely moved")
    elif moved < 0.5 * scale:
        out.append(f"the {palette.mover} moved around but ended where it started")
    target = obs.tracks.get(palette.target) if palette.target else None
    goal = target.first() if target else None
    ended = mover.ended()
    if goal is None and moved >= 0.5 * scale:
        where = _where(last.centroid, first.centroid, 0.5 * scale)
        out.append(f"the {palette.mover} {ended} {moved:.0f} pixels {where} where it started")
    if goal is not None:
        d = _dist(last, goal)
        where = _where(last.centroid, goal.centroid, 0.5 * scale)
        near = "at" if d <= 1.0 * scale else ("near" if d <= 2 * scale else "far from")
        out.append(f"the {palette.mover} {ended} {where} the {palette.target} "
                   f"({near} it, {100 * d / max(obs.size):.0f}% of the frame away)")
        dists = [(_dist(s, goal), i) for i, s in enumerate(mover.sightings) if s is not None]
        best, when = min(dists)
        if best < d - 0.5 * scale:
            out.append(f"the {palette.mover} was closest to the {palette.target} in frame "
                       f"{when} and then moved away")
        elif d > 1.0 * scale and when < len(mover.sightings) - 1:
            out.append(f"the {palette.mover} never got closer to the {palette.target} after "
                       f"frame {when}")
    out += _wall_facts(obs, palette, first, last)
    return out


def _wall_facts(obs: Observation, palette: Palette, first: Sighting,
                last: Sighting) -> list[str]:
    """Which side of each wall line the mover started and ended on, and, where it never
    crossed, where the wall's nearest opening is from where it ended."""
    out = []
    for wall in obs.walls:
        axis, kind = (1, "horizontal") if wall.horizontal else (0, "vertical")
        sides = ("above", "below") if wall.horizontal else ("left of", "right of")
        a, b = (sides[s.centroid[axis] >= wall.at] for s in (first, last))
        if a != b:
            out.append(f"the {palette.mover} started {a} the {kind} wall and ended {b} it")
            continue
        out.append(f"the {palette.mover} stayed {a} the {kind} wall")
        if wall.openings:
            along = last.centroid[1 - axis]
            gap = min(wall.openings, key=lambda g: abs(g - along))
            where = ("left of" if gap < along else "right of") if wall.horizontal else \
                ("above" if gap < along else "below")
            out.append(f"the nearest opening in the {kind} wall is {where} where the "
                       f"{palette.mover} ended, "
                       f"{100 * abs(gap - along) / max(obs.size):.0f}% of the frame along it"
                       if abs(gap - along) > 0.02 * max(obs.size) else
                       f"the {palette.mover} ended in line with an opening in the {kind} wall")
    return out


def _object_facts(obs: Observation, palette: Palette, name: str, scale: float) -> list[str]:
    track = obs.tracks.get(name)
    first, last = (track.first(), track.last()) if track else (None, None)
    if track is None or first is None or last is None:
        return []
    out = []
    w0, h0 = first.bbox[2] - first.bbox[0] + 1, first.bbox[3] - first.bbox[1] + 1
    w1, h1 = last.bbox[2] - last.bbox[0] + 1, last.bbox[3] - last.bbox[1] + 1
    size, moved = max(w0, h0), _dist(first, last)
    rise = max(first.centroid[1] - s.centroid[1] for s in track.sightings if s is not None)
    # Only an object that stayed in place can be said to change shape (one that moved
    # changes its outline by perspective); a door swinging open keeps its box but changes
    # which pixels it covers.
    reshaped = moved < 0.5 * size and (
        abs(w1 - w0) > max(0.15 * w0, 2) or abs(h1 - h0) > max(0.15 * h0, 2)
        or abs(last.area - first.area) > 0.2 * first.area
        or (track.overlap is not None and track.overlap < 0.8))
    if moved < 0.5 * size and not reshaped and rise < 0.5 * size:
        out.append(f"the {name} did not move")
    else:
        if reshaped:
            same = "" if track.overlap is None else \
                f", {100 * track.overlap:.0f}% of its pixels where they were"
            out.append(f"the {name} changed shape (outline {w0}x{h0} to {w1}x{h1} "
                       f"pixels{same})")
        if rise >= 0.5 * size:
            out.append(f"the {name} rose {rise:.0f} pixels in the image at its highest")
        elif moved >= 0.5 * size:
            out.append(f"the {name} moved {moved:.0f} pixels but never rose")
    target = obs.tracks.get(palette.target) if palette.target else None
    goal = target.last() if target else None
    if goal is not None and name != palette.target:
        x0, y0, x1, y1 = goal.bbox
        cx, cy = last.centroid
        inside = x0 <= cx <= x1 and y0 <= cy <= y1
        where = _where(last.centroid, goal.centroid, 0.5 * scale)
        ended = track.ended()
        out.append(f"the {name} {ended} on the {palette.target}" if inside else
                   f"the {name} {ended} {where} the {palette.target} "
                   f"({100 * _dist(last, goal) / max(obs.size):.0f}% of the frame away)")
    return out


def describe(palette: Palette) -> str:
    """Returns the scene as a critic prompt states it ("The gripper is ...; the bin is ...")."""
    parts = [f"the {c.name} is {c.description}" for c in palette.colours]
    return "In the frames, " + "; ".join(parts) + "."


def diagnose(obs: Observation) -> str:
    """Returns the observation as a short English diagnosis, one sentence a fact."""
    if not obs.facts:
        return "Nothing in the frames could be recognised."
    return " ".join(f[0].upper() + f[1:] + "." for f in obs.facts)


# --- what the sentences say, as patterns ------------------------------------------------------
# The stand-in coder's terms are called for by what a diagnosis says (``DenseTerm.calls_for``);
# these patterns match the sentences above (lower case), so wording and patterns change
# together.


def ended_away(target: str) -> tuple[str, ...]:
    """The mover ended away from ``target``, or came close and moved away again."""
    return (rf"ended [^.]*the {target} \((near|far from) it",
            rf"closest to the {target} in frame \d+ and then moved away")


def went_nowhere(mover: str) -> tuple[str, ...]:
    """The mover barely moved, or moved about and came back."""
    return (rf"the {mover} barely moved", rf"the {mover} moved around but ended where it started")


def stayed_behind_a_wall() -> tuple[str, ...]:
    """The mover never crossed a wall line."""
    return (r"stayed (above|below|left of|right of) the (horizontal|vertical) wall",)


def did_not_move(name: str) -> str:
    """An object stayed where it was."""
    return rf"the {name} did not move"


def never_rose(name: str) -> str:
    """An object moved but never rose."""
    return rf"the {name} moved \d+ pixels but never rose"


def ended_off(name: str, target: str) -> str:
    """An object ended (or was last seen) away from ``target``."""
    return rf"the {name} (ended|was last seen)[^.]*(above|below|left of|right of)[^.]*the {target}"


def never_appeared(signal: str) -> str:
    """A signal (a glow) never appeared."""
    return rf"the {signal} never appeared"
