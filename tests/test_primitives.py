"""The primitive format: files our generator writes read back exactly; hand-made files are read
with the documented conventions; every malformed item fails with a message naming it."""

import copy
import json
import math

import numpy as np
import pytest

from deep_irl.mdp.primitives import PrimitiveError, generate_primitives, parse_primitives, read_primitives


@pytest.mark.parametrize("headings,reverse", [(8, False), (16, True)])
def test_generated_files_read_back(tmp_path, headings, reverse):
    ps = generate_primitives(headings, 1.0, 0.5, turns=(1, 2), reverse=reverse)
    path = tmp_path / "p.json"
    ps.save(path)
    back = read_primitives(path)
    assert len(back) == len(ps) and back.n_headings == headings
    assert back.motion_model == ("reeds_shepp" if reverse else "ackermann")
    assert back.max_per_heading == (10 if reverse else 5)
    assert np.array_equal(back.end_offset, ps.end_offset) and np.array_equal(back.table, ps.table)
    assert back.reverse.sum() == (len(ps) // 2 if reverse else 0)
    for p in back.primitives:
        # every arc has at least the minimum radius and ends on a lattice point at its end heading
        if p.arc_length > 0:
            assert p.trajectory_radius >= 1.0 - 1e-9
        x, y, yaw = p.poses[-1]
        assert abs(x / 0.5 - round(x / 0.5)) < 1e-9 and abs(y / 0.5 - round(y / 0.5)) < 1e-9
        assert abs(math.remainder(yaw - back.heading_angles[p.end_angle_index], 2 * math.pi)) < 1e-9
        # consecutive poses are at most half a cell apart, so swept cells are 8-neighbours
        steps = np.hypot(*np.diff(np.vstack([[0, 0], p.poses[:, :2]]), axis=0).T)
        assert steps.max() <= 0.25 + 1e-9
    assert len(back.sha256) == 64


def _hand_made():
    """A 4-heading file written by hand: a straight east and a left arc to north (radius 1 m)."""
    r = 1.0
    arc = [[r * math.sin(t), r * (1 - math.cos(t)), t] for t in np.linspace(0, math.pi / 2, 7)[1:]]
    return {
        "version": 1.0,
        "lattice_metadata": {
            "motion_model": "ackermann",
            "turning_radius": 1.0,
            "grid_resolution": 0.5,
            "num_of_headings": 4,
            "heading_angles": [0.0, math.pi / 2, math.pi, -math.pi / 2],
            "number_of_trajectories": 3,
        },
        "primitives": [
            {"trajectory_id": 0, "start_angle_index": 0, "end_angle_index": 0, "left_turn": False,
             "trajectory_radius": 0.0, "trajectory_length": 0.5, "arc_length": 0.0, "straight_length": 0.5,
             "poses": [[0.25, 0.0, 0.0], [0.5, 0.0, 0.0]]},
            {"trajectory_id": 1, "start_angle_index": 0, "end_angle_index": 1, "left_turn": True,
             "trajectory_radius": r, "trajectory_length": math.pi / 2, "arc_length": math.pi / 2,
             "straight_length": 0.0, "poses": arc},
            {"trajectory_id": 2, "start_angle_index": 1, "end_angle_index": 1, "left_turn": False,
             "trajectory_radius": 0.0, "trajectory_length": 0.5, "arc_length": 0.0, "straight_length": 0.5,
             "poses": [[0.0, -0.25, math.pi / 2], [0.0, -0.5, math.pi / 2]]},
        ],
    }  # fmt: skip


def test_hand_made_file_follows_the_conventions(tmp_path):
    path = tmp_path / "hand.json"
    path.write_text(json.dumps(_hand_made()))
    ps = read_primitives(path)
    # x along +col, y up (-row): the left arc east -> north ends 2 cells right, 2 cells up
    assert ps.end_offset.tolist() == [[0, 1], [-2, 2], [1, 0]]
    assert ps.table.tolist() == [[0, 1], [2, -1], [-1, -1], [-1, -1]]
    assert ps.action.tolist() == [0, 1, 0]
    assert ps.reverse.tolist() == [False, False, True]  # heading north, moving south
    assert ps.features[1].tolist() == [1.0, 0.0, pytest.approx(math.pi / 2)]
    assert ps.swept[1][-1].tolist() == [-2, 2] and ps.swept[1][0].tolist() in ([0, 0], [0, 1])


def _broken(path, edit):
    doc = copy.deepcopy(_hand_made())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda d: d.pop("primitives"), "missing top-level key 'primitives'"),
        (lambda d: d["lattice_metadata"].pop("heading_angles"), "lacks 'heading_angles'"),
        (lambda d: d["lattice_metadata"].update(number_of_trajectories=5), "number_of_trajectories is 5"),
        (lambda d: d["lattice_metadata"].update(motion_model="hovercraft"), "motion_model"),
        (lambda d: d["primitives"][1].update(end_angle_index=4), "primitive 1: end_angle_index is 4"),
        (lambda d: d["primitives"][0]["poses"].append([0.6, 0.0, 0.0]), "primitive 0: the last pose"),
        (lambda d: d["primitives"][1]["poses"][-1].__setitem__(2, 0.3), "primitive 1: the last pose's yaw"),
        (lambda d: d["primitives"][2].update(trajectory_id=0), "trajectory_id 0 is not a new integer"),
        (lambda d: d["primitives"][0].update(poses=[[1.0, 0.0, 0.0]]), "consecutive poses"),
        (lambda d: d["primitives"][0].pop("arc_length"), r"primitive 0: lacks \['arc_length'\]"),
    ],
)
def test_malformed_files_name_the_item(tmp_path, edit, match):
    path = _broken(tmp_path / "bad.json", edit)
    with pytest.raises(PrimitiveError, match=match) as e:
        read_primitives(path)
    assert str(path) in str(e.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(PrimitiveError, match="no such file"):
        read_primitives(tmp_path / "none.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(PrimitiveError, match="not valid JSON"):
        read_primitives(tmp_path / "x.json")
    with pytest.raises(PrimitiveError, match="top level"):
        parse_primitives([], "list")
