"""What a VLM could see in an episode's frames: colour detectors and tracks.

The critic stand-in (issue 16) gets what a VLM gets, the frames and the prompt, nothing else.
This is its eyes: given an episode's PNG frames and a ``Palette`` (the colours a critic prompt
states), it finds each object per frame (colour mask, 4-connected components, the component
its rule picks) and tracks it over the frames; ``benchmark/floor/fm/observations.py`` says what the
tracks show, in sentences.

Detectors per task (``envs/scenes.py``; colours read off 256x256 frames, also hold at 128):

- maze, maze_wall (top-down): the fingers, pink-red through the faint arm; the goal marker, a
  green disc; walls, orange-brown, as lines (rows/columns mostly wall) with openings (gaps).
- pick_place, bin (oblique): the goal marker is a small red sphere (bin: the blue bin); the
  block the darkest neutral grey (its shaded sides; its lit top has the floor's grey); the
  gripper in two steps, the arm's lowest blue link (the wrist), then dark grey just below.
- kitchen: the arm is the pale greenish white of the Franka; the microwave the near-black box
  at the left, whose door opening changes which pixels it covers; the knob is too small to
  read, but the burner it lights glows red.
- Meta-World (reach, pick-place, drawer-open): the gripper is Sawyer's cyan finger; the goal
  a saturated red/blue/green sphere; the puck pure dark red (the arm's red is greyer); the
  drawer light green (the arm passing in front of it reads as a change of shape).

What the critic cannot see (its errors come from here, not from a script):

- Depth: positions are 2-D; "above the goal" in an oblique frame can mean behind it, and a
  tracked part offset from the grip point (Meta-World's one cyan finger) reads "near", not "at".
- Occlusion: a block held at the goal hides the goal marker, the arm hides walls, a raised
  gripper leaves the frame: reported not seen, the last sighting standing for the end.
- Colour confusion: Fetch's block has the floor's grey, its fingers the grey of arm links and
  floor, the arm's blue is near the bin's; a blob of floor or shadow under the wrist can be
  taken for the fingers. In kitchen, dark cabinets touching the microwave merge with it; the
  arm is tracked as a whole, not its hand.
- Sparse frames: what happens between two frames (a gate passed and left again) is unseen.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image

Box = tuple[float, float, float, float]
"""(x0, y0, x1, y1) as fractions of the image width and height."""
Pixels = tuple[int, int, int, int]  # (x0, y0, x1, y1) in pixels


@dataclass(frozen=True)
class Colour:
    """One object's look, as a prompt would state it, and how to find it in a frame."""

    name: str
    """Name used in the diagnosis ("gripper", "block", "goal marker")."""
    description: str
    """The words a critic prompt uses for it ("red fingers seen from above")."""
    rgb: tuple[tuple[int, int, int], ...]
    """Reference colours (lit and shaded faces) as 0-255 RGB."""
    tolerance: float
    """Largest distance to the nearest reference colour for a pixel to count."""
    chroma_weight: float = 1.0
    """Weight of the colour's tint (R-G, B-G) in the distance; above 1 separates tinted greys."""
    luma_weight: float = 1.0
    """Weight of brightness in the distance; below 1 tolerates shading."""
    region: Box = (0.0, 0.0, 1.0, 1.0)
    """Where in the frame to look (the prompt's "at the left of the frame")."""
    exclude: tuple[Box, ...] = ()
    """Parts of the frame never searched (e.g. the robot's base, of the same colour)."""
    pick: str = "largest"
    """Which component is the object: "largest", "lowest" (bottom-most), or "all" (union)."""
    min_pixels: int = 4
    """Components smaller than this (at 256x256; scaled by frame area) are noise."""
    below: str | None = None
    """Search only just below this other entry's blob in the same frame (the fingers hang
    below the wrist): from its bottom down 1.5 times its height, 1.5 times as wide."""


@dataclass(frozen=True)
class Palette:
    """A task's scene as a critic prompt describes it: its objects and their roles."""

    colours: tuple[Colour, ...]
    mover: str
    """The object the policy moves directly (gripper, fingers, hand)."""
    target: str | None = None
    """Where things should end (goal marker, bin), if the scene shows it."""
    objects: tuple[str, ...] = ()
    """Objects the policy should move (block, microwave)."""
    obstacle: str | None = None
    """Static walls whose lines the mover must pass through gaps."""
    signals: tuple[str, ...] = ()
    """Things whose appearing is the observation (a burner glowing red once it is on)."""

    def colour(self, name: str) -> Colour:
        """Returns the entry ``name``."""
        found = [c for c in self.colours if c.name == name]
        if found:
            return found[0]
        raise KeyError(f"palette has no {name!r}; it has {[c.name for c in self.colours]}")


@dataclass(frozen=True)
class Sighting:
    """Where one object was seen in one frame (pixels; y grows downward)."""

    centroid: tuple[float, float]
    area: int
    bbox: tuple[int, int, int, int]
    """(x0, y0, x1, y1), inclusive."""


@dataclass(frozen=True)
class Track:
    """One object over the frames; None where it was not seen."""

    name: str
    sightings: tuple[Sighting | None, ...]
    overlap: float | None = None
    """Intersection over union of the object's pixels in its first and last sighting: below
    1 where it changed shape or place (a door opening), None if seen at most once."""

    def seen(self) -> list[int]:
        """Returns the frame indices where the object was seen."""
        return [i for i, s in enumerate(self.sightings) if s is not None]

    def ended(self) -> str:
        """Returns "ended", or "was last seen in frame k," where the object left the view
        (its last sighting then stands for where it ended, and the sentence says so)."""
        return "ended" if self.sightings[-1] is not None else \
            f"was last seen in frame {self.seen()[-1]},"

    def first(self) -> Sighting | None:
        """Returns the first sighting."""
        return next((s for s in self.sightings if s is not None), None)

    def last(self) -> Sighting | None:
        """Returns the last sighting (where the object was last seen)."""
        return next((s for s in reversed(self.sightings) if s is not None), None)


@dataclass(frozen=True)
class WallLine:
    """A straight wall across the scene, and the openings (gates) in it."""

    horizontal: bool
    at: int
    """Its image row (horizontal) or column (vertical), pixels."""
    openings: tuple[int, ...]
    """Centres of the gaps along it (columns of a horizontal wall, rows of a vertical one)."""


# --- pixels ---------------------------------------------------------------------------------

def decode(png: bytes) -> np.ndarray:
    """Returns the (H, W, 3) uint8 RGB array of a PNG (ValueError if it is not an image)."""
    try:
        with Image.open(io.BytesIO(png)) as im:
            return np.asarray(im.convert("RGB"))
    except OSError as exc:  # PIL's UnidentifiedImageError is an OSError
        raise ValueError(f"not a readable image ({exc})") from exc


def colour_mask(frame: np.ndarray, colour: Colour, window: Pixels | None = None) -> np.ndarray:
    """Returns the boolean mask of pixels matching ``colour`` inside its region (and inside
    ``window``, pixels (x0, y0, x1, y1) exclusive, if given)."""
    px = frame.astype(np.float32)
    h, w = px.shape[:2]
    luma = px.mean(axis=2)
    chroma = np.stack([px[..., 0] - px[..., 1], px[..., 2] - px[..., 1]], axis=-1)
    best = np.full((h, w), np.inf, dtype=np.float32)
    for ref in np.asarray(colour.rgb, dtype=np.float32):
        d_l = (luma - ref.mean()) * colour.luma_weight
        d_c = (chroma - np.array([ref[0] - ref[1], ref[2] - ref[1]])) * colour.chroma_weight
        best = np.minimum(best, np.sqrt(d_l ** 2 + (d_c ** 2).sum(axis=-1)))
    mask = best <= colour.tolerance
    keep = np.zeros_like(mask)
    x0, y0, x1, y1 = _pixels(colour.region, w, h)
    keep[y0:y1, x0:x1] = True
    for box in colour.exclude:
        x0, y0, x1, y1 = _pixels(box, w, h)
        keep[y0:y1, x0:x1] = False
    if window is not None:  # pixels outside the window are dropped (the frame edge clips it)
        x0, y0, x1, y1 = (max(v, 0) for v in window)
        keep[:y0], keep[y1:], keep[:, :x0], keep[:, x1:] = False, False, False, False
    return mask & keep


def _below(s: Sighting) -> Pixels:
    """Returns the search window just below a sighting (see ``Colour.below``)."""
    x0, y0, x1, y1 = s.bbox
    w, h = x1 - x0 + 1, y1 - y0 + 1
    return (x0 - w // 4, y1 + 1, x1 + 1 + w // 4, y1 + 1 + (3 * h) // 2)


def _pixels(box: Box, w: int, h: int) -> Pixels:
    x0, y0, x1, y1 = (int(round(v * s)) for v, s in zip(box, (w, h, w, h)))
    return x0, y0, x1, y1


def components(mask: np.ndarray) -> np.ndarray:
    """Returns 4-connected component labels of ``mask`` (0 = background, 1.. = components).

    Label propagation with numpy: every mask pixel takes the smallest label among itself and
    its neighbours, then the label of the pixel its label names (pointer jumping, so a long
    wall converges in a few dozen rounds, not one per pixel of its length), until nothing
    changes; labels are then renumbered 1..n.
    """
    h, w = mask.shape
    big = h * w + 1
    labels = np.where(mask, np.arange(1, h * w + 1).reshape(h, w), big)
    while True:
        nxt = labels.copy()
        nxt[1:, :] = np.minimum(nxt[1:, :], labels[:-1, :])
        nxt[:-1, :] = np.minimum(nxt[:-1, :], labels[1:, :])
        nxt[:, 1:] = np.minimum(nxt[:, 1:], labels[:, :-1])
        nxt[:, :-1] = np.minimum(nxt[:, :-1], labels[:, 1:])
        nxt = np.where(mask, nxt, big)
        nxt[mask] = nxt.ravel()[nxt[mask] - 1]  # a mask pixel's label names a mask pixel
        if np.array_equal(nxt, labels):
            break
        labels = nxt
    out = np.zeros((h, w), dtype=np.int32)
    roots = np.unique(labels[mask])
    out[mask] = np.searchsorted(roots, labels[mask]) + 1
    return out


def find(frame: np.ndarray, colour: Colour, window: Pixels | None = None
         ) -> tuple[Sighting | None, np.ndarray | None]:
    """Returns where ``colour``'s object is in ``frame`` (within ``window``) and its pixel
    mask; (None, None) if it is not seen."""
    mask = colour_mask(frame, colour, window)
    if not mask.any():
        return None, None
    labels = components(mask)
    sizes = np.bincount(labels.ravel())[1:]
    floor = max(1, round(colour.min_pixels * mask.size / 256 ** 2))
    ok = [i + 1 for i, s in enumerate(sizes) if s >= floor]
    if not ok:
        return None, None
    if colour.pick == "all":
        chosen = np.isin(labels, ok)
    elif colour.pick == "lowest":
        bottoms = [np.nonzero(labels == k)[0].max() for k in ok]
        chosen = labels == ok[int(np.argmax(bottoms))]
    else:
        chosen = labels == ok[int(np.argmax(sizes[np.array(ok) - 1]))]
    ys, xs = np.nonzero(chosen)
    return Sighting((float(xs.mean()), float(ys.mean())), int(ys.size),
                    (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))), chosen


def wall_lines(frames: Sequence[np.ndarray], colour: Colour,
               cover: float = 0.5) -> tuple[WallLine, ...]:
    """Returns the obstacle's lines: rows and columns it covers for ``cover`` of the colour's
    search region, with the gaps along them at least 0.6 of the wall's thickness wide.

    Walls do not move, so a pixel counts if it matches in any frame: the arm drawn over a
    wall in one frame does not cut the line.
    """
    mask = np.logical_or.reduce([colour_mask(f, colour) for f in frames])
    h, w = mask.shape
    x0, y0, x1, y1 = _pixels(colour.region, w, h)
    lines = []
    for horizontal, sums, span, lo in ((True, mask.sum(axis=1), x1 - x0, x0),
                                       (False, mask.sum(axis=0), y1 - y0, y0)):
        for run in _runs(np.nonzero(sums >= cover * span)[0]):
            at = int(round(run.mean()))
            along = mask[at, x0:x1] if horizontal else mask[y0:y1, at]
            gaps = [g for g in _runs(np.nonzero(~along)[0]) if g.size >= 0.6 * run.size]
            lines.append(WallLine(horizontal, at, tuple(int(round(g.mean())) + lo
                                                        for g in gaps)))
    return tuple(lines)


def _runs(idx: np.ndarray) -> list[np.ndarray]:
    """Splits sorted indices into runs of consecutive ones."""
    if idx.size == 0:
        return []
    return np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)


def track_colour(images: Sequence[np.ndarray], colour: Colour, under: Track | None) -> Track:
    """Tracks ``colour`` over the frames (only below ``under``'s blobs, if given)."""
    if under is None:
        found = [find(im, colour) for im in images]
    else:
        found = [find(im, colour, _below(s)) if s is not None else (None, None)
                 for im, s in zip(images, under.sightings)]
    masks = [m for _, m in found if m is not None]
    overlap = None if len(masks) < 2 else \
        float((masks[0] & masks[-1]).sum() / max((masks[0] | masks[-1]).sum(), 1))
    return Track(colour.name, tuple(s for s, _ in found), overlap)
