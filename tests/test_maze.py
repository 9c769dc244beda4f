"""Maze layouts: goals and labels, scaling, refusal of bad geometry, position lookup."""
import itertools

import numpy as np
import pytest

from khepera_mj import maze


def layout(name, **kw):
    return maze.build_layout(maze.named_maze(name, **kw))


def test_goal_counts_and_labels():
    assert layout("tmaze").goal_labels == ("L", "R")
    assert layout("eight-goal").goal_labels == tuple(
        "".join(p) for p in itertools.product("LR", repeat=3))
    assert len(set(layout("depth4").goal_labels)) == 16


def test_enlarged_doubles_lengths_not_widths():
    small, big = layout("eight-goal"), layout("enlarged")
    for a, b in zip(small.segments, big.segments):
        assert a.label == b.label
        assert b.length == pytest.approx(2 * a.length)
        width = lambda s: min(s.rect[2] - s.rect[0], s.rect[3] - s.rect[1])
        assert width(b) == pytest.approx(width(a)) == pytest.approx(0.14)
    for a, b in zip(small.junctions, big.junctions):
        assert np.allclose(np.array(b.pos), 2 * np.array(a.pos))


def test_overlap_is_refused_naming_the_parameter():
    with pytest.raises(maze.MazeError, match=r"lengths\[3\]"):
        layout("eight-goal", lengths=(0.5, 0.75, 0.5, 0.7))
    with pytest.raises(maze.MazeError, match="width"):
        layout("eight-goal", width=0.05)
    with pytest.raises(maze.MazeError, match="depth"):
        maze.build_layout(maze.MazeParams(depth=0, lengths=(0.5,)))
    with pytest.raises(maze.MazeError, match="lengths has"):
        maze.build_layout(maze.MazeParams(depth=3, lengths=(0.5, 0.5)))
    with pytest.raises(maze.MazeError, match="unknown maze"):
        maze.named_maze("nine-goal")


def test_segment_at_follows_the_corridors():
    lay = layout("eight-goal")
    j0 = lay.junctions[0].pos
    pts = np.array([[0.0, 0.1], [j0[0], j0[1]], [-0.3, j0[1]], [0.3, j0[1]], [5.0, 5.0]])
    labels = [lay.label_of(s) for s in lay.segment_at(pts)]
    assert labels == ["", "", "L", "R", None]
    for g in lay.goals:  # the centre of each goal zone lies in its own leaf corridor
        c = [(g.rect[0] + g.rect[2]) / 2, (g.rect[1] + g.rect[3]) / 2]
        assert lay.label_of(lay.segment_at([c])[0]) == g.label


def test_walls_enclose_the_free_space():
    lay = layout("eight-goal")
    boxes = np.array(maze.wall_boxes(lay))
    free = lay._rects
    # no wall box overlaps a corridor
    for b in boxes:
        overlap = (np.minimum(b[2], free[:, 2]) - np.maximum(b[0], free[:, 0]) > 1e-9) & \
                  (np.minimum(b[3], free[:, 3]) - np.maximum(b[1], free[:, 1]) > 1e-9)
        assert not overlap.any()
    # a ring of points just outside each corridor's free space is either free or wall
    t = lay.params.wall_thickness / 2
    for r in free:
        for x, y in [(r[0] - t, (r[1] + r[3]) / 2), (r[2] + t, (r[1] + r[3]) / 2),
                     ((r[0] + r[2]) / 2, r[1] - t), ((r[0] + r[2]) / 2, r[3] + t)]:
            in_wall = ((boxes[:, 0] <= x) & (x <= boxes[:, 2]) & (boxes[:, 1] <= y)
                       & (y <= boxes[:, 3])).any()
            assert in_wall or lay.segment_at([[x, y]])[0] >= 0
