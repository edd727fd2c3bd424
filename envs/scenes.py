"""What each task's frames look like, as a critic prompt would state it: its palette.

One place per task for the colours of the objects in its rendered frames (read off frames
rendered with the task's camera at 256x256, ``rsbench render``), for the frame-only critic
(``benchmark.floor.fm.vision``). Reference colours are several shades of one material (lit top,
shaded sides); ``observations.describe`` turns the descriptions into the sentence a prompt gives
a VLM ("In the frames, the gripper is ...; the goal marker is a bright green disc; ...").
"""

from __future__ import annotations

from benchmark.floor.fm.vision import Colour, Palette

_GRID = (0.1, 0.1, 0.9, 0.9)  # the maze grid inside its border in the top-down frame

MAZE = Palette(
    colours=(
        Colour("gripper", "seen as its two fingers, pink-red, through the faint "
               "transparent arm", ((248, 186, 186), (200, 150, 150), (140, 104, 104)),
               tolerance=22.0, luma_weight=0.3, region=_GRID),
        Colour("goal marker", "a bright green disc", ((116, 248, 116), (90, 200, 90)),
               tolerance=30.0, luma_weight=0.3, region=_GRID),
        Colour("wall", "orange-brown blocks in straight lines", ((216, 120, 48), (208, 124, 60)),
               tolerance=25.0, region=_GRID, pick="all"),
    ),
    mover="gripper", target="goal marker", obstacle="wall")
"""maze and maze_wall: top-down view, the robot at the bottom edge."""

_BASE = (0.0, 0.0, 0.45, 0.5)  # Fetch's torso and base, dark grey like the block
_SHOULDER = (0.0, 0.0, 0.4, 0.2)  # the arm's blue shoulder link, fixed in the frame
_TORSO = (0.0, 0.2, 0.35, 0.5)  # blue trim at the foot of the torso
_BLOCK = Colour("block", "a small black cube", ((24, 24, 24), (36, 36, 36), (46, 46, 46)),
                tolerance=8.0, chroma_weight=4.0, exclude=(_BASE,))
_WRIST = Colour("wrist", "the arm's lowest blue link, right above the gripper",
                ((32, 96, 136), (64, 200, 248), (8, 56, 88), (48, 144, 200), (72, 184, 248)),
                tolerance=18.0, luma_weight=0.3, exclude=(_SHOULDER, _TORSO), pick="lowest",
                min_pixels=12)
_FINGERS = Colour("gripper", "its two dark grey fingers, just below the wrist",
                  ((44, 46, 48), (52, 52, 56), (64, 64, 68), (70, 72, 72), (90, 90, 94)),
                  tolerance=10.0, chroma_weight=2.0, luma_weight=0.5, below="wrist",
                  pick="all", min_pixels=3)

PICK_PLACE = Palette(
    colours=(_WRIST, _FINGERS, _BLOCK,
             Colour("goal marker", "a small red sphere in the air", ((248, 6, 6), (170, 0, 0)),
                    tolerance=40.0, luma_weight=0.3)),
    mover="gripper", target="goal marker", objects=("block",))
"""pick_place: oblique view from the table's far side, the robot at the left."""

BIN = Palette(
    colours=(_WRIST, _FINGERS, _BLOCK,
             Colour("bin", "an open blue box on the table",
                    ((16, 56, 112), (36, 100, 190), (48, 128, 248)), tolerance=22.0,
                    luma_weight=0.3, exclude=(_BASE,))),
    mover="gripper", target="bin", objects=("block",))
"""bin: the pick_place view; the bin is the target (no goal marker is drawn)."""

KITCHEN = Palette(
    colours=(
        Colour("arm", "pale greenish white, reaching in from the right",
               ((208, 216, 200), (176, 184, 168), (232, 240, 224)), tolerance=12.0,
               chroma_weight=3.0, luma_weight=0.2, min_pixels=40),
        Colour("microwave", "the black box at the left, its door facing the camera",
               ((32, 32, 32), (44, 44, 44), (58, 58, 58)), tolerance=9.0, chroma_weight=3.0,
               region=(0.0, 0.3, 0.45, 0.98)),
        Colour("red burner glow", "a burner on the stove glowing red once its knob is on",
               ((176, 8, 8), (128, 16, 16), (84, 24, 24)), tolerance=40.0, luma_weight=0.3,
               region=(0.35, 0.66, 0.85, 0.98), min_pixels=6),
    ),
    mover="arm", objects=("microwave",), signals=("red burner glow",))
"""kitchen: from behind the robot's right shoulder; microwave left, knobs above the stove."""

# Meta-World (its corner camera): Sawyer's fingers are one cyan and one white, the arm dark
# red; goal sites are small saturated spheres whose colour depends on the task.
_MW_FINGER = Colour("gripper", "seen as its cyan finger (the other one is white)",
                    ((0, 248, 248), (0, 216, 216), (0, 180, 180)), tolerance=40.0,
                    luma_weight=0.3)


def _mw_goal(description: str, rgb: tuple[tuple[int, int, int], ...]) -> Colour:
    return Colour("goal marker", description, rgb, tolerance=40.0, luma_weight=0.3)


MW_REACH = Palette(
    colours=(_MW_FINGER, _mw_goal("a small bright red sphere (brighter than the dark red arm)",
                                  ((230, 0, 0), (200, 0, 0)))),
    mover="gripper", target="goal marker")
MW_PICK_PLACE = Palette(
    colours=(_MW_FINGER,
             Colour("puck", "a small pure dark red cylinder on the table",
                    ((104, 0, 0), (90, 0, 0)), tolerance=16.0),
             _mw_goal("a small blue sphere", ((0, 0, 220), (0, 0, 180)))),
    mover="gripper", target="goal marker", objects=("puck",))
MW_DRAWER_OPEN = Palette(
    colours=(_MW_FINGER,
             Colour("drawer", "a light green box with a white handle",
                    ((80, 136, 80), (104, 172, 104), (92, 152, 92)), tolerance=16.0,
                    chroma_weight=1.5, luma_weight=0.3),
             _mw_goal("a small bright green sphere", ((0, 184, 0), (0, 150, 0)))),
    mover="gripper", target="goal marker", objects=("drawer",))
"""The Meta-World tasks the contract tests run (tagged ``representative``)."""

PALETTES: dict[str, Palette] = {"maze": MAZE, "maze_wall": MAZE, "pick_place": PICK_PLACE,
                                "bin": BIN, "kitchen": KITCHEN, "mw/reach-v3": MW_REACH,
                                "mw/pick-place-v3": MW_PICK_PLACE,
                                "mw/drawer-open-v3": MW_DRAWER_OPEN}


def palette_for(task: str) -> Palette:
    """Returns the palette of ``task``'s frames."""
    try:
        return PALETTES[task]
    except KeyError:
        raise KeyError(f"no palette for task {task!r}; known: {sorted(PALETTES)}") from None
