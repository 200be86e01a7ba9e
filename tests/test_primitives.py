"""The primitive format: files our generator writes read back exactly; hand-made files are read
with the documented conventions; every malformed item fails with a message naming it."""

import copy
import json
import math

import numpy as np
import pytest
import torch

from deep_irl.mdp import StateLatticeMDP
from deep_irl.mdp.primitives import (
    PrimitiveError,
    generate_primitives,
    parse_primitives,
    pose_cell,
    read_primitives,
)
from deep_irl.testing.lattice_dense import dense_state_lattice
from deep_irl.testing.nav2_like import nav2_like_doc, write_nav2_like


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
        # deep-irl's own generator samples every half cell or closer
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


def _one(poses, start=0, end=0, headings=None):
    """A one-primitive document at 0.5 m cells with the given poses."""
    angles = headings or [0.0, math.pi / 4]
    return {
        "version": 1.0,
        "lattice_metadata": {
            "motion_model": "ackermann", "turning_radius": 1.0, "grid_resolution": 0.5,
            "num_of_headings": len(angles), "heading_angles": angles, "number_of_trajectories": 1,
        },
        "primitives": [
            {"trajectory_id": 0, "start_angle_index": start, "end_angle_index": end, "left_turn": False,
             "trajectory_radius": 0.0, "trajectory_length": 1.0, "arc_length": 0.0, "straight_length": 1.0,
             "poses": poses},
        ],
    }  # fmt: skip


def _cells(a):
    return {tuple(v) for v in np.asarray(a).tolist()}


def test_nav2_spaced_poses_read_and_sweep_every_cell_between_them(tmp_path):
    """Poses 0.0525 m apart on a 0.05 m grid (as Nav2's 0.5 m turning-radius files): the file reads,
    and a curve sweeps the cells it crosses between two poses, which no pose lies in."""
    path = tmp_path / "output.json"
    doc = write_nav2_like(path)
    steps = [
        np.abs(np.diff(np.vstack([[0, 0], np.array(p["poses"])[:, :2]]), axis=0)).max()
        for p in doc["primitives"]
    ]
    assert max(steps) == pytest.approx(0.0525, abs=1e-4)  # more than one cell apart
    ps = read_primitives(path)
    assert len(ps) == 24 and ps.extra_meta["stopping_threshold"] == 5
    between = 0
    for p, swept, trace in zip(ps.primitives, ps.swept, ps.trace, strict=True):
        dr, dc = pose_cell(p.poses[:, 0], p.poses[:, 1], ps.grid_resolution)
        at_poses = set(zip(dr.tolist(), dc.tolist(), strict=True)) | {(0, 0)}
        assert _cells(trace) <= _cells(swept) and at_poses <= _cells(swept)
        assert trace[0].tolist() == [0, 0] and trace[-1].tolist() == swept[-1].tolist()
        assert np.abs(np.diff(trace, axis=0)).max() == 1  # single 8-connected moves
        between += bool(_cells(trace) - at_poses)
    assert between >= 8  # every turn of the 8-heading set crosses a cell that no pose lies in
    # a map that blocks only such a cell makes the primitive unavailable, as the dense reference says
    p = next(i for i, (q, t) in enumerate(zip(ps.primitives, ps.trace, strict=True))
             if _cells(t) - set(zip(*pose_cell(q.poses[:, 0], q.poses[:, 1], 0.05), strict=True)) - {(0, 0)})  # fmt: skip
    dr, dc = pose_cell(ps.primitives[p].poses[:, 0], ps.primitives[p].poses[:, 1], 0.05)
    hidden = sorted(_cells(ps.trace[p]) - set(zip(dr.tolist(), dc.tolist(), strict=True)) - {(0, 0)})[0]
    passable = np.ones((24, 24), dtype=bool)
    r0, c0 = 12, 12
    passable[r0 + hidden[0], c0 + hidden[1]] = False
    mdp = StateLatticeMDP(torch.from_numpy(passable), ps)
    k, a = int(ps.start[p]), int(ps.action[p])
    assert not bool(mdp.available[0, a, k, r0, c0])


def test_swept_cells_at_corners_and_edges_are_conservative():
    # a 45-degree straight from a cell centre passes exactly through the corner: all four cells
    diag = parse_primitives(_one([[0.25, 0.25, math.pi / 4], [0.5, 0.5, math.pi / 4]], 1, 1), "diag")
    assert _cells(diag.swept[0]) == {(0, 0), (-1, 0), (0, 1), (-1, 1)}
    assert diag.trace[0].tolist() == [[0, 0], [-1, 1]]  # drawn as one diagonal move
    for blocked in ((-1, 0), (0, 1)):  # either corner cell blocked: not available
        passable = np.ones((5, 5), dtype=bool)
        passable[2 + blocked[0], 2 + blocked[1]] = False
        assert not bool(StateLatticeMDP(torch.from_numpy(passable), diag).available[0, 0, 1, 2, 2])
    # a straight along a cell edge (half a cell off the centre line) sweeps both sides
    edge = parse_primitives(_one([[0.0, 0.25, 0.0], [1.0, 0.25, 0.0], [1.0, 0.0, 0.0]]), "edge")
    assert {(-1, 1), (0, 1), (-1, 2), (0, 2)} <= _cells(edge.swept[0])
    # in-place rotations (Nav2's diff / omni files) sweep their own cell only
    turn = parse_primitives(_one([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 4]], 0, 1), "spin")
    assert diag.margin == 1 and turn.swept[0].tolist() == [[0, 0]] and turn.trace[0].tolist() == [[0, 0]]


def test_nav2_spaced_availability_matches_the_dense_reference():
    """The fast availability against the dense reference's own swept-cell rule, on a map of
    single-cell obstacles, with poses 1.05 cells apart."""
    doc = nav2_like_doc(8, 0.5, 0.1, 0.105)
    ps = parse_primitives(doc, "nav2-like")
    rng = np.random.default_rng(3)
    passable = rng.random((13, 13)) > 0.08
    mdp = StateLatticeMDP(torch.from_numpy(passable), ps)
    dense = dense_state_lattice(passable, doc)
    S = mdp.n_states
    assert mdp.state_mask.reshape(-1).numpy().tolist() == dense.valid.tolist()
    assert np.array_equal(mdp.available[0].reshape(mdp.n_actions, S).T.numpy(), dense.available)


def test_collinear_primitive_features_are_one_cost():
    """With 8 headings every turn changes the heading by pi/4: turn and heading_change move together
    and only their sum per turn is learned; a forward-only file offers no reverse cost."""
    eight = generate_primitives(8, 1.0, 0.5)
    info = eight.collinear_features()
    assert info["absent"] == ["reverse"] and info["folded"]["heading_change"][0] == "turn"
    assert info["folded"]["heading_change"][1] == pytest.approx(math.pi / 4)
    costs = eight.penalty_costs({"turn": 0.5, "reverse": 9.0, "heading_change": 2.0})
    assert costs == {"turn": pytest.approx(0.5 + 2.0 * math.pi / 4)}
    sixteen = generate_primitives(16, 1.0, 0.5, reverse=True)
    assert sixteen.collinear_features() == {"folded": {}, "absent": []}
