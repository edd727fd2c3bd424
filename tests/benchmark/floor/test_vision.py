"""The frame-only perception of the critic stand-in: detectors, tracks and diagnoses."""

import numpy as np
import pytest

from benchmark.floor.fm import observations, vision
from benchmark.floor.fm.request import to_png
from benchmark.floor.fm.vision import Colour, Palette
from envs.scenes import PALETTES, palette_for

TASKS = ("maze", "maze_wall", "pick_place", "bin", "kitchen")
SIZE, FRAMES = 128, 5


# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("vision")


@pytest.fixture(scope="module")
def episodes():
    """PNG frames of one demo and one random episode (seed 0) of every task."""
    from benchmark.cli.tasks import render_episode

    out = {}
    for task in TASKS:
        for policy in ("demo", "random"):
            frames, _, _ = render_episode(task, 0, policy, FRAMES, SIZE)
            out[task, policy] = [to_png(f) for f in frames]
    return out


def _diagnosis(pngs, task):
    return observations.diagnose(observations.observe(pngs, palette_for(task)))


# --- on rendered frames ---------------------------------------------------------------------

@pytest.mark.parametrize("task", TASKS)
def test_every_palette_object_is_found_in_the_first_frame(episodes, task):
    palette = palette_for(task)
    first = vision.decode(episodes[task, "demo"][0])
    obs = observations.observe(episodes[task, "demo"][:1], palette)
    for colour in palette.colours:
        if colour.name in palette.signals:  # the burner glows only once the knob is on
            continue
        if colour.name == palette.obstacle:
            assert obs.walls and all(w.openings for w in obs.walls), f"{task}: walls"
            continue
        sighting = obs.tracks[colour.name].sightings[0]
        assert sighting is not None, f"{task}: {colour.name} not found"
        assert 0 < sighting.area < 0.5 * first.shape[0] * first.shape[1]


@pytest.mark.parametrize("task", ["mw/reach-v3", "mw/pick-place-v3", "mw/drawer-open-v3"])
def test_metaworld_palette_objects_are_found_in_the_initial_scene(task, tmp_path):
    from benchmark.cli.tasks import render_initial

    png, _ = render_initial(task, 0, tmp_path / "scene.png", SIZE)
    obs = observations.observe([png.read_bytes()], palette_for(task))
    assert all(t.sightings[0] is not None for t in obs.tracks.values()), obs.tracks


def test_the_same_frames_give_the_same_observation(episodes):
    from benchmark.cli.tasks import render_episode

    again = [to_png(f) for f in render_episode("maze_wall", 0, "demo", FRAMES, SIZE)[0]]
    assert again == episodes["maze_wall", "demo"]  # rendering itself is deterministic
    one = observations.observe(episodes["maze_wall", "demo"], palette_for("maze_wall"))
    two = observations.observe(again, palette_for("maze_wall"))
    assert one == two and observations.diagnose(one) == observations.diagnose(two)


@pytest.mark.parametrize("task", TASKS)
def test_demo_and_random_episodes_read_differently(episodes, task):
    assert _diagnosis(episodes[task, "demo"], task) != _diagnosis(episodes[task, "random"], task)


def test_what_the_frames_show_per_task(episodes):
    said = {key: _diagnosis(pngs, key[0]) for key, pngs in episodes.items()}
    assert "gripper started above the horizontal wall and ended below it" in \
        said["maze_wall", "demo"]
    assert "gripper stayed above the horizontal wall" in said["maze_wall", "random"]
    assert "gripper ended on the goal marker" in said["maze", "demo"]
    assert "far from it" in said["maze", "random"]
    assert "block rose" in said["pick_place", "demo"]
    assert "block did not move" in said["pick_place", "random"]
    assert "block ended on the bin" in said["bin", "demo"]
    assert "block ended on the bin" not in said["bin", "random"]
    assert "microwave changed shape" in said["kitchen", "demo"]
    assert "red burner glow appeared" in said["kitchen", "demo"]
    assert "microwave did not move" in said["kitchen", "random"]
    assert "red burner glow never appeared" in said["kitchen", "random"]


def test_a_goal_hidden_behind_the_block_is_reported_not_seen(episodes):
    obs = observations.observe(episodes["pick_place", "demo"], palette_for("pick_place"))
    goal = obs.tracks["goal marker"]
    assert goal.sightings[0] is not None and goal.sightings[-1] is None
    assert "goal marker is not visible in frames" in observations.diagnose(obs)


# --- on drawn frames: the detectors' rules --------------------------------------------------

RED = Colour("dot", "a red dot", ((220, 20, 20),), tolerance=30.0)
GREEN = Colour("goal", "a green square", ((20, 200, 20),), tolerance=30.0)
BROWN = Colour("wall", "a brown bar", ((150, 80, 20),), tolerance=30.0, pick="all")
PALETTE = Palette((RED, GREEN, BROWN), mover="dot", target="goal", obstacle="wall")


def _frame(dot=None, goal=(50, 50), wall_gap=None, size=64):
    im = np.full((size, size, 3), 255, dtype=np.uint8)
    gx, gy = goal
    im[gy - 3:gy + 3, gx - 3:gx + 3] = (20, 200, 20)
    if wall_gap is not None:
        im[30:33, :] = (150, 80, 20)
        im[30:33, wall_gap:wall_gap + 6] = 255
    if dot is not None:
        x, y = dot
        im[y - 2:y + 2, x - 2:x + 2] = (220, 20, 20)
    return to_png(im)


def test_components_are_four_connected():
    mask = np.zeros((6, 6), dtype=bool)
    mask[0, 0] = mask[1, 1] = True  # diagonal neighbours: two components
    mask[3:5, 2:6] = True
    labels = vision.components(mask)
    assert labels.max() == 3 and labels[0, 0] != labels[1, 1]
    assert len(set(labels[3:5, 2:6].ravel())) == 1


def test_largest_and_lowest_components_are_picked():
    im = np.full((40, 40, 3), 255, dtype=np.uint8)
    im[2:12, 2:12] = (220, 20, 20)  # big, high
    im[30:33, 30:33] = (220, 20, 20)  # small, low
    assert vision.find(im, RED)[0].area == 100
    low = Colour("dot", "", RED.rgb, RED.tolerance, pick="lowest")
    assert vision.find(im, low)[0].bbox == (30, 30, 32, 32)
    away = Colour("dot", "", RED.rgb, RED.tolerance, exclude=((0.0, 0.0, 0.5, 0.5),))
    assert vision.find(im, away)[0].area == 9


def test_a_mover_that_turns_back_and_a_missing_frame_are_described():
    frames = [_frame((10, 10)), _frame(None), _frame((45, 45)), _frame((15, 12))]
    obs = observations.observe(frames, PALETTE)
    text = observations.diagnose(obs)
    assert "The dot is not visible in frame 1." in text
    assert "closest to the goal in frame 2 and then moved away" in text
    assert "ended above and left of the goal" in text


def test_crossing_a_wall_line_is_seen():
    crossed = [_frame((5, 10), wall_gap=0), _frame((3, 31), wall_gap=0),
               _frame((50, 52), wall_gap=0)]
    stayed = [_frame((5, 10), wall_gap=0), _frame((40, 20), wall_gap=0)]
    obs = observations.observe(crossed, PALETTE)
    assert [(w.horizontal, w.at, w.openings) for w in obs.walls] == [(True, 31, (2,))]
    assert "started above the horizontal wall and ended below it" in observations.diagnose(obs)
    text = observations.diagnose(observations.observe(stayed, PALETTE))
    assert "stayed above the horizontal wall" in text
    assert "nearest opening in the horizontal wall is left of where the dot ended" in text


def test_an_object_that_changes_shape_in_place_is_seen():
    door = Colour("door", "a grey door", ((60, 60, 60),), tolerance=10.0)
    palette = Palette((GREEN, door), mover="goal", objects=("door",))
    shut = np.full((64, 64, 3), 255, dtype=np.uint8)
    shut[10:50, 10:30] = 60
    opened = np.full((64, 64, 3), 255, dtype=np.uint8)
    opened[10:50, 10:30] = 60
    opened[20:45, 14:26] = 200  # the inside shows where the door swung away
    same = observations.diagnose(observations.observe([to_png(shut)] * 2, palette))
    moved = observations.diagnose(observations.observe([to_png(shut), to_png(opened)], palette))
    assert "The door did not move." in same and "The door changed shape" in moved
    assert "goal is not visible in any frame" in same


def test_palettes_name_their_roles_and_unknown_tasks_are_refused():
    for palette in PALETTES.values():
        names = {c.name for c in palette.colours}
        roles = {palette.mover, palette.target, palette.obstacle, *palette.objects,
                 *palette.signals} - {None}
        assert roles <= names
        assert all(c.below in names for c in palette.colours if c.below)
        said = observations.describe(palette)
        assert all(f"the {c.name} is {c.description}" in said for c in palette.colours)
    with pytest.raises(KeyError, match="no palette for task 'nope'"):
        palette_for("nope")
    with pytest.raises(ValueError, match="no frames"):
        observations.observe([], PALETTE)
    with pytest.raises(ValueError, match="not a readable image"):
        observations.observe([b"\x89PNG\r\n\x1a\n broken"], PALETTE)
    with pytest.raises(ValueError, match="differ in size"):
        observations.observe([_frame((10, 10)), _frame((10, 10), size=48)], PALETTE)
