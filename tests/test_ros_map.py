"""ROS map_server import (deep_irl.io.ros_map): Nav2 map_io semantics, coordinates, CSV paths."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from deep_irl.data.grid import GridDataset
from deep_irl.io.map_features import map_features
from deep_irl.io.recorded_paths import (
    densify_cells,
    line_cells,
    path_to_cells,
    read_path_csv,
    ros_map_dataset,
)
from deep_irl.io.ros_map import RosMapError, cell_to_world, load_ros_map, world_to_cell
from deep_irl.mdp.grid import MOVES_8

YAML_DEFAULTS = {
    "resolution": 0.05,
    "origin": [0.0, 0.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def write_map(folder, pixels, name="map", ext="pgm", **keys):
    """Write an image (uint8 (H, W), (H, W, 3) or (H, W, 4)) and its map YAML; return the YAML path."""
    img = f"{name}.{ext}"
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(folder / img)
    doc = dict(YAML_DEFAULTS, image=img, **keys)
    lines = []
    for k, v in doc.items():
        if v is None:
            continue
        lines.append(f"{k}: {v}")
    path = folder / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_csv(path, rows, header=None):
    text = "" if header is None else header + "\n"
    text += "".join(",".join(f"{v!r}" for v in row) + "\n" for row in rows)
    path.write_text(text)
    return path


def assert_valid_moves(cells, passable):
    """Every step is one 8-connected move between passable cells, without corner cutting."""
    for k in range(1, len(cells)):
        (pr, pc), (r, c) = cells[k - 1], cells[k]
        dr, dc = int(r - pr), int(c - pc)
        assert (dr, dc) in MOVES_8[1:], (k, cells[k - 1], cells[k])
        assert passable[r, c]
        if dr and dc:
            assert passable[pr + dr, pc] and passable[pr, pc + dc]


# ---------------------------------------------------------------------- modes and thresholds
GREYS = np.array([[255, 0, 205, 254], [128, 100, 80, 51]], dtype=np.uint8)


def test_trinary_pgm_by_hand(tmp_path):
    m = load_ros_map(write_map(tmp_path, GREYS))
    # occ = (255 - v) / 255: 0, 1, 0.196078 (> free 0.196: unknown), 0.0039 | 0.498, 0.608, 0.686, 0.8
    assert m.occupancy.dtype == np.int8
    assert m.occupancy.tolist() == [[0, 100, -1, 0], [-1, -1, 100, 100]]
    assert m.mode == "trinary" and m.shape == (2, 4)


def test_trinary_negate(tmp_path):
    m = load_ros_map(write_map(tmp_path, GREYS, negate=1))
    # occ = v / 255: 1, 0, 0.804, 0.996 | 0.502, 0.392, 0.314, 0.2 (0.2 > 0.196: unknown)
    assert m.occupancy.tolist() == [[100, 0, 100, 100], [-1, -1, -1, -1]]


def test_thresholds_are_strict(tmp_path):
    # v = 51, negate: occ = 51 / 255 = 0.2 exactly; "free" needs occ < free_thresh, "occupied" occ > occ_th.
    px = np.array([[51, 50, 52]], dtype=np.uint8)
    m = load_ros_map(write_map(tmp_path, px, negate=1, free_thresh=0.2, occupied_thresh=0.9))
    assert m.occupancy.tolist() == [[-1, 0, -1]]
    m = load_ros_map(write_map(tmp_path, px, negate=1, free_thresh=0.1, occupied_thresh=0.2))
    assert m.occupancy.tolist() == [[-1, -1, 100]]


def test_png_and_pgm_agree(tmp_path):
    a = load_ros_map(write_map(tmp_path, GREYS, name="a", ext="pgm"))
    b = load_ros_map(write_map(tmp_path, GREYS, name="b", ext="png"))
    rgb = load_ros_map(write_map(tmp_path, np.repeat(GREYS[:, :, None], 3, 2), name="c", ext="png"))
    assert np.array_equal(a.occupancy, b.occupancy) and np.array_equal(a.occupancy, rgb.occupancy)


def test_colour_mean_and_trinary_alpha(tmp_path):
    # Trinary averages alpha in (map_server's historical rule): opaque black RGBA has mean
    # floor((0 + 0 + 0 + 65535) / 4) / 65535 = 0.24999 -> occ 0.75 > 0.65: occupied; opaque grey 200
    # RGBA: floor((3 * 51400 + 65535) / 4) / 65535 = 0.8382 -> occ 0.162 < 0.196: free, while the same
    # grey without alpha has occ 55 / 255 = 0.216: unknown; fully transparent white: occ 0.25: unknown.
    rgba = np.array(
        [[[0, 0, 0, 255], [200, 200, 200, 255], [255, 255, 255, 0], [255, 0, 0, 255]]], dtype=np.uint8
    )
    m = load_ros_map(write_map(tmp_path, rgba, name="rgba", ext="png"))
    # red (255, 0, 0, 255): floor((65535 + 0 + 0 + 65535) / 4) / 65535 = 0.5 -> occ 0.5: unknown
    assert m.occupancy.tolist() == [[100, 0, -1, -1]]
    rgb = load_ros_map(write_map(tmp_path, rgba[:, :, :3], name="rgb", ext="png"))
    # without alpha: black occ 1, grey 200 occ 0.216, white 0, red mean 85 -> occ 0.667 > 0.65
    assert rgb.occupancy.tolist() == [[100, -1, 0, 100]]


def test_scale_mode(tmp_path):
    px = np.array([[255, 0, 128, 200, 64]], dtype=np.uint8)
    m = load_ros_map(write_map(tmp_path, px, mode="scale", free_thresh=0.25, occupied_thresh=0.75))
    # 128: occ 127/255 = 0.49804 -> rint((0.49804 - 0.25) / 0.5 * 100) = rint(49.6) = 50
    # 200: occ 0.2157 < 0.25 -> 0; 64: occ 0.749 -> rint(99.8) = 100 (not above occupied_thresh)
    assert m.occupancy.tolist() == [[0, 100, 50, 0, 100]]
    rgba = np.array([[[128, 128, 128, 255], [128, 128, 128, 254], [0, 0, 0, 0]]], dtype=np.uint8)
    m = load_ros_map(
        write_map(tmp_path, rgba, name="s", ext="png", mode="scale", free_thresh=0.25, occupied_thresh=0.75)
    )
    # scale ignores alpha in the mean but marks any not fully opaque pixel unknown
    assert m.occupancy.tolist() == [[50, -1, -1]]
    neg = load_ros_map(
        write_map(tmp_path, px, name="n", mode="scale", negate=1, free_thresh=0.25, occupied_thresh=0.75)
    )
    # negate: occ = v / 255: 1 -> 100, 0 -> 0, 0.50196 -> rint(50.39) = 50, 0.784 -> 100, 0.251 -> rint(0.2) = 0
    assert neg.occupancy.tolist() == [[100, 0, 50, 100, 0]]


def test_raw_mode(tmp_path):
    px = np.array([[0, 50, 100, 101, 255]], dtype=np.uint8)
    m = load_ros_map(write_map(tmp_path, px, mode="raw"))
    assert m.occupancy.tolist() == [[0, 50, 100, -1, -1]]
    # Nav2 ignores negate in raw mode
    n = load_ros_map(write_map(tmp_path, px, name="n", mode="raw", negate=1))
    assert np.array_equal(m.occupancy, n.occupancy)


def test_image_path_relative_to_yaml_and_absolute(tmp_path):
    sub = tmp_path / "maps"
    sub.mkdir()
    y = write_map(sub, GREYS)
    assert load_ros_map(y).image_path == str(sub / "map.pgm")
    y2 = tmp_path / "abs.yaml"
    y2.write_text(y.read_text().replace("image: map.pgm", f"image: {sub / 'map.pgm'}"))
    assert np.array_equal(load_ros_map(y2).occupancy, load_ros_map(y).occupancy)


# ---------------------------------------------------------------------- coordinates
def test_world_cell_round_trip_with_origin(tmp_path):
    H, W, res, ox, oy = 20, 30, 0.05, -3.5, 2.25
    m = load_ros_map(write_map(tmp_path, np.full((H, W), 255), resolution=res, origin=[ox, oy, 0.0]))
    rows, cols = np.mgrid[0:H, 0:W]
    x, y = m.cell_to_world(rows, cols)
    r2, c2 = m.world_to_cell(x, y)
    assert np.array_equal(r2, rows) and np.array_equal(c2, cols)
    # row H - 1, col 0 is the lower-left corner: its centre is origin + res / 2
    assert np.allclose(cell_to_world(H - 1, 0, res, (ox, oy), (H, W)), (ox + res / 2, oy + res / 2))
    assert world_to_cell(ox + 1e-6, oy + 1e-6, res, (ox, oy), (H, W)) == (H - 1, 0)
    top_right = world_to_cell(ox + W * res - 1e-6, oy + H * res - 1e-6, res, (ox, oy), (H, W))
    assert top_right == (0, W - 1)
    # a point in a cell maps to it anywhere inside the cell
    assert m.world_to_cell(ox + 2.7 * res, oy + (H - 5 + 0.9) * res) == (4, 2)


def test_dataset_origin_matches_map(tmp_path):
    px = np.full((6, 8), 255)
    y = write_map(tmp_path, px, resolution=0.1, origin=[1.5, -2.0, 0.0])
    csv = write_csv(tmp_path / "p.csv", [(1.55, -1.95), (2.25, -1.45)])
    ds = ros_map_dataset(y, [csv])
    assert np.allclose(ds.origin, [[1.5, -2.0]]) and np.allclose(ds.cell_size, [0.1])
    assert tuple(ds.trajectories[0][0]) == (5, 0)  # the lower-left cell
    assert tuple(ds.trajectories[0][-1]) == (0, 7)  # (2.25, -1.45): col 7, row 6 - 1 - 5 = 0


def test_yaw_warns(tmp_path):
    with pytest.warns(UserWarning, match="yaw"):
        load_ros_map(write_map(tmp_path, GREYS, origin=[0.0, 0.0, 0.5]))


# ---------------------------------------------------------------------- features
def test_features_distance_unknown_and_layers(tmp_path):
    px = np.full((3, 5), 255, dtype=np.uint8)
    px[1, 2] = 0  # occupied
    px[0, 4] = 205  # unknown
    y = write_map(tmp_path, px, resolution=0.5)
    m = load_ros_map(y)
    Image.fromarray(np.arange(15, dtype=np.uint8).reshape(3, 5) * 17).save(tmp_path / "layer.png")
    np.save(tmp_path / "height.npy", np.arange(15.0).reshape(3, 5))
    feats, passable, names, units = map_features(
        m, extra_layers={"texture": tmp_path / "layer.png", "height": tmp_path / "height.npy"}
    )
    assert names == ["passable", "obstacle_distance", "texture", "height"]
    assert units[:2] == ["1", "m"]
    assert feats.dtype == np.float32 and feats.shape == (4, 3, 5)
    assert not passable[1, 2] and not passable[0, 4] and passable.sum() == 13
    d = feats[1]
    assert d[1, 2] == 0 and d[0, 4] == 0
    assert d[1, 0] == pytest.approx(1.0)  # two cells from (1, 2) at 0.5 m
    assert d[0, 0] == pytest.approx(np.sqrt(5) * 0.5)
    assert d[2, 4] == pytest.approx(1.0)  # (0, 4) two rows up; (1, 2) is sqrt(5) cells away
    assert np.allclose(feats[2], np.arange(15).reshape(3, 5) * 17 / 255)
    assert np.allclose(feats[3], np.arange(15).reshape(3, 5))
    clipped, *_ = map_features(m, distance_clip=0.6)
    assert clipped[1].max() == pytest.approx(0.6)
    _, p_unknown, *_ = map_features(m, unknown_passable=True)
    assert p_unknown[0, 4] and not p_unknown[1, 2]


# ---------------------------------------------------------------------- CSV paths
def open_map(tmp_path, H=8, W=10, walls=(), res=1.0, origin=(0.0, 0.0)):
    px = np.full((H, W), 255, dtype=np.uint8)
    for r, c in walls:
        px[r, c] = 0
    return write_map(tmp_path, px, resolution=res, origin=[origin[0], origin[1], 0.0])


def xy(r, c, H, res=1.0, origin=(0.0, 0.0)):
    """World centre of cell (r, c)."""
    return (origin[0] + (c + 0.5) * res, origin[1] + (H - 1 - r + 0.5) * res)


def test_line_walk_by_hand():
    assert [rc[:2] for rc in line_cells(0, 0, 2, 4)] == [
        (0, 0),
        (0, 1),
        (1, 1),
        (1, 2),
        (1, 3),
        (2, 3),
        (2, 4),
    ]
    assert line_cells(0, 0, 2, 2) == [(0, 0, False), (1, 1, True), (2, 2, True)]
    free = np.ones((3, 5), dtype=bool)
    # orthogonal corner turns merge into diagonals: a Bresenham-like path of max(|dr|, |dc|) moves
    assert densify_cells([(0, 0), (2, 4)], free).tolist() == [[0, 0], [1, 1], [1, 2], [2, 3], [2, 4]]
    # 4-connectivity keeps the staircase
    four = densify_cells([(0, 0), (2, 2)], free, connectivity=4)
    assert four.tolist() == [[0, 0], [0, 1], [1, 1], [1, 2], [2, 2]]


def test_densify_never_cuts_corners():
    p = np.ones((4, 4), dtype=bool)
    p[0, 1] = False  # the corner next to the diagonal (0, 0) -> (1, 1)
    cells = densify_cells([(0, 0), (2, 2)], p)
    assert cells.tolist() == [[0, 0], [1, 0], [1, 1], [2, 2]]
    assert_valid_moves(cells, p)
    # a merge that would cut a wall corner is not made
    q = np.ones((3, 5), dtype=bool)
    q[1, 0] = False
    cells = densify_cells([(0, 0), (2, 4)], q)
    assert cells.tolist() == [[0, 0], [0, 1], [1, 2], [2, 3], [2, 4]]
    assert_valid_moves(cells, q)


def test_csv_paths_snapped_densified_and_valid(tmp_path):
    H, res, origin = 8, 0.25, (-1.0, 3.0)
    walls = [(r, 5) for r in range(0, 6)]
    y = open_map(tmp_path, H=H, walls=walls, res=res, origin=origin)
    pts = [(0, 0), (7, 3), (7, 8), (1, 9), (1, 7)]  # around the wall's lower end
    world = [xy(r, c, H, res, origin) for r, c in pts]
    a = write_csv(
        tmp_path / "a.csv", [(t * 0.5, x, y_) for t, (x, y_) in enumerate(world)], header="time,x,y"
    )
    # headerless x, y with jitter inside the cells and repeated points
    jitter = [(x + 0.1 * res, y_ - 0.2 * res) for x, y_ in world[:3]] + [world[2]]
    b = write_csv(tmp_path / "b.csv", jitter)
    ds = ros_map_dataset(y, [a, b], goal="last")
    assert isinstance(ds, GridDataset) and ds.n_maps == 2 and len(ds) == 2
    m = load_ros_map(y)
    for cells in ds.trajectories:
        assert_valid_moves(cells, ds.passable[0])
        assert not np.any(np.all(cells[1:] == cells[:-1], axis=1))  # no duplicates
    t0 = ds.trajectories[0]
    assert tuple(t0[0]) == (0, 0) and tuple(t0[-1]) == (1, 7)
    for r, c in pts:
        assert any((row == (r, c)).all() for row in t0)  # every recorded cell is visited
    assert ds.goals[0][1, 7] and ds.goals[0].sum() == 1 and ds.goals[1][7, 8]
    assert ds.feature_names == ["passable", "obstacle_distance"]
    assert ds.meta["map_entries"] == "one per path"
    # the same cells through the lower-level API
    assert np.array_equal(path_to_cells(m, a), t0)
    # save / load round trip keeps everything valid
    ds.save(tmp_path / "ds.npz")
    back = GridDataset.load(tmp_path / "ds.npz")
    assert np.array_equal(back.trajectories[0], t0)


def test_goal_modes(tmp_path):
    H = 6
    y = open_map(tmp_path, H=H, W=6)
    a = write_csv(tmp_path / "a.csv", [xy(0, 0, H), xy(0, 5, H)])
    b = write_csv(tmp_path / "b.csv", [xy(5, 0, H), xy(5, 5, H)])
    shared = ros_map_dataset(y, [a, b], goal="shared")
    assert shared.n_maps == 1 and shared.goals[0].sum() == 2
    none = ros_map_dataset(y, [a, b], goal=None)
    assert none.n_maps == 1 and none.goals is None
    c = write_csv(tmp_path / "c.csv", [xy(1, 5, H), xy(0, 5, H), xy(0, 4, H)])
    with pytest.raises(RosMapError, match="another"):
        ros_map_dataset(y, [a, c], goal="shared")
    loop = write_csv(tmp_path / "loop.csv", [xy(0, 0, H), xy(0, 3, H), xy(0, 0, H)])
    with pytest.raises(RosMapError, match="loop.csv") as e:
        ros_map_dataset(y, [loop], goal="last")
    assert "goal=None" in str(e.value)
    assert len(ros_map_dataset(y, [loop], goal=None).trajectories[0]) == 7


def test_csv_columns(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("# recorded\nstamp, yaw, y, x\n1.0, 0, 2.0, 1.0\n\n2.0, 0, 3.0, 1.5\n")
    rec = read_path_csv(p)
    assert rec.xy.tolist() == [[1.0, 2.0], [1.5, 3.0]] and rec.t.tolist() == [1.0, 2.0]
    assert rec.lines.tolist() == [3, 5]
    q = tmp_path / "q.txt"
    q.write_text("0.0 1.0 2.0\n1.0 1.5 3.0\n")
    assert read_path_csv(q, columns=("t", "x", "y")).xy.tolist() == [[1.0, 2.0], [1.5, 3.0]]
    assert read_path_csv(q).t.tolist() == [2.0, 3.0]  # headerless default: x, y, t


# ---------------------------------------------------------------------- errors name the file
def expect_error(func, fragment, *more):
    with pytest.raises(RosMapError) as e:
        func()
    msg = str(e.value)
    assert str(fragment) in msg, msg
    for m in more:
        assert m in msg, msg
    return msg


def test_map_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [map.pgm\nresolution: 0.05\n")
    expect_error(lambda: load_ros_map(bad), bad, "not valid YAML")
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("just a string\n")
    expect_error(lambda: load_ros_map(scalar), scalar, "mapping")
    y = write_map(tmp_path, GREYS, name="nothr", free_thresh=None, negate=None)
    expect_error(lambda: load_ros_map(y), y, "missing keys", "free_thresh", "negate")
    expect_error(lambda: load_ros_map(tmp_path / "nope.yaml"), tmp_path / "nope.yaml", "no such")
    y = write_map(tmp_path, GREYS, name="noimg")
    (tmp_path / "noimg.pgm").unlink()
    expect_error(lambda: load_ros_map(y), tmp_path / "noimg.pgm", "does not exist", str(y))
    y = write_map(tmp_path, GREYS, name="mode", mode="fancy")
    expect_error(lambda: load_ros_map(y), y, "unknown mode")
    y = write_map(tmp_path, GREYS, name="orig", origin=[0.0, 0.0])
    expect_error(lambda: load_ros_map(y), y, "origin")
    y = write_map(tmp_path, GREYS, name="res", resolution=0)
    expect_error(lambda: load_ros_map(y), y, "resolution")
    y = write_map(tmp_path, GREYS, name="thr", free_thresh=0.8, occupied_thresh=0.6)
    expect_error(lambda: load_ros_map(y), y, "thresholds")
    junk = tmp_path / "junk.pgm"
    y = write_map(tmp_path, GREYS, name="junk")
    (tmp_path / "junk.pgm").write_bytes(b"not an image")
    expect_error(lambda: load_ros_map(y), junk, "cannot read")


def test_layer_size_mismatch(tmp_path):
    m = load_ros_map(write_map(tmp_path, GREYS))
    Image.fromarray(np.zeros((3, 4), dtype=np.uint8)).save(tmp_path / "small.png")
    msg = expect_error(
        lambda: map_features(m, extra_layers={"grass": tmp_path / "small.png"}),
        tmp_path / "small.png",
        "3 x 4",
        "2 x 4",
    )
    assert "Resample" in msg
    expect_error(
        lambda: map_features(m, extra_layers={"passable": tmp_path / "small.png"}),
        "small.png",
        "already used",
    )


def test_path_errors(tmp_path):
    H = 6
    y = open_map(tmp_path, H=H, W=6, walls=[(r, 3) for r in range(H)], res=0.5, origin=(1.0, 1.0))
    out = write_csv(tmp_path / "out.csv", [(1.2, 1.2), (10.0, 1.2)])
    expect_error(lambda: ros_map_dataset(y, [out]), out, "line 2", "outside the map", "x in [1, 4)")
    wall = write_csv(tmp_path / "wall.csv", [xy(1, 0, H, 0.5, (1.0, 1.0)), xy(1, 5, H, 0.5, (1.0, 1.0))])
    expect_error(lambda: ros_map_dataset(y, [wall]), wall, "crosses impassable cell (1, 3)", "through a wall")
    inwall = write_csv(tmp_path / "inwall.csv", [xy(1, 0, H, 0.5, (1.0, 1.0)), xy(2, 3, H, 0.5, (1.0, 1.0))])
    expect_error(lambda: ros_map_dataset(y, [inwall]), inwall, "line 2", "impassable cell (2, 3)")
    empty = tmp_path / "empty.csv"
    empty.write_text("# nothing\n\n")
    expect_error(lambda: ros_map_dataset(y, [empty]), empty, "empty")
    header_only = tmp_path / "header.csv"
    header_only.write_text("x,y\n")
    expect_error(lambda: read_path_csv(header_only), header_only, "no points")
    nan = tmp_path / "nan.csv"
    nan.write_text("x,y\n1.2,nan\n")
    expect_error(lambda: read_path_csv(nan), nan, "line 2", "NaN")
    noxy = tmp_path / "noxy.csv"
    noxy.write_text("a,b\n1,2\n")
    expect_error(lambda: read_path_csv(noxy), noxy, "'x' and 'y'")
    back = tmp_path / "back.csv"
    back.write_text("t,x,y\n1,1.2,1.2\n0,1.3,1.2\n")
    expect_error(lambda: read_path_csv(back), back, "line 3", "Sort")


def test_diagonal_squeeze_between_walls_is_an_error():
    p = np.ones((3, 3), dtype=bool)
    p[0, 1] = p[1, 0] = False
    with pytest.raises(RosMapError, match="squeezes diagonally"):
        densify_cells([(0, 0), (1, 1)], p, where="sq.csv")
