"""``rsbench render --frames``: evenly spaced frames of one demo or random episode."""

import io
import sys

import numpy as np
import pytest
from PIL import Image
from waiting import run_command

from benchmark.cli.main import main
from benchmark.cli.tasks import render_episode, render_initial

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]


def _pixels(path):
    return np.asarray(Image.open(io.BytesIO(path.read_bytes())))


def test_render_writes_n_frames_and_prints_their_paths(tmp_path):
    out = tmp_path / "frames"
    done = run_command([*RSBENCH, "render", "--task", "maze_wall", "--seed", "3", "--policy",
                        "random", "--frames", "3", "--size", "32", "--out", str(out)],
                       "rsbench render")
    assert done.returncode == 0, done.stderr
    paths = done.stdout.split()
    assert paths == [str(out / f"frame_{i:02d}.png") for i in range(3)]
    assert sorted(p.name for p in out.iterdir()) == ["frame_00.png", "frame_01.png",
                                                     "frame_02.png"]
    frames = [_pixels(out / name) for name in ("frame_00.png", "frame_02.png")]
    assert frames[0].shape == (32, 32, 3) and not np.array_equal(*frames)
    assert "random policy: 120 steps, no success" in done.stderr


def test_the_first_frame_is_the_initial_scene_and_the_last_the_end(tmp_path):
    frames, steps, success = render_episode("maze_wall", 0, "demo", 2, 48)
    initial, _ = render_initial("maze_wall", 0, tmp_path / "initial.png", 48)
    assert np.array_equal(frames[0], _pixels(initial))
    assert success and steps == 120 and not np.array_equal(frames[0], frames[1])
    one, _, _ = render_episode("maze_wall", 0, "demo", 1, 48)
    assert len(one) == 1 and np.array_equal(one[0], frames[0])


@pytest.mark.filterwarnings("ignore::UserWarning")  # Meta-World's scripted policy's gains
def test_an_early_end_spaces_the_frames_over_the_steps_played():
    frames, steps, success = render_episode("mw/reach-v3", 0, "demo", 3, 32)
    assert success and steps < 500 and len(frames) == 3  # Meta-World ends on success


def test_bad_render_input_exits_2_with_a_message(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    full = tmp_path / "full"
    full.mkdir()
    (full / "frame_00.png").write_bytes(b"earlier")
    cases = [
        (["--task", "mazee", "--frames", "2", "--out", str(tmp_path / "x")],
         "unknown task 'mazee'; did you mean 'maze'?"),
        (["--task", "maze", "--frames", "0", "--out", str(tmp_path / "x")],
         "--frames must be between 1 and 101"),
        (["--task", "maze", "--frames", "2", "--out", str(a_file)], "is a file; give a folder"),
        (["--task", "maze", "--frames", "2", "--out", str(full)], "already holds frame files"),
        (["--task", "maze", "--policy", "demo", "--out", str(tmp_path / "x")],
         "--policy needs --frames N"),
        (["--task", "maze", "--frames", "2", "--repeat", "3", "--out", str(tmp_path / "x")],
         "--repeat times the initial scene only"),
        (["--task", "maze", "--frames", "2", "--seed", "-1", "--out", str(tmp_path / "x")],
         "--seed must be 0 or more"),
    ]
    for argv, message in cases:
        assert main(["render", *argv]) == 2, argv
        assert message in capsys.readouterr().err
    assert a_file.read_text() == "keep me" and (full / "frame_00.png").read_bytes() == b"earlier"
    assert not (tmp_path / "x").exists()
