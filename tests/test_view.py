"""The 3-D view of a mission: the Scene checks itself and survives a save and a load, the page
holds plotly and every trace, `replan mission --out` then `replan view` write it, and headless
Chromium draws it (the mesh in its coverage colours and the path in PATH_COLOUR)."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from experiments import cli
from replan import view
from replan.mission import MissionConfig, run_mission
from replan.vehicle import TRI_TON
from replan.view import PATH_COLOUR, Scene, scene_from_mission, write_html

CAMERAS = {"forward": (64.4, 50.4, -13.2), "downward": (66.0, 51.8, -90.0)}
LAYERS = ("before/any", "before/downward", "after/any", "after/downward")


def grid_mesh(n: int = 30, size_m: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy square of 2 (n - 1)^2 faces: vertices (n^2, 3), faces (m, 3)."""
    x, y = np.meshgrid(np.linspace(0, size_m, n), np.linspace(0, size_m, n))
    z = 0.3 * np.sin(x) * np.cos(y)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()  # lower-left corner of each cell
    lower = np.column_stack([a, a + 1, a + n])
    upper = np.column_stack([a + 1, a + n + 1, a + n])
    return vertices, np.vstack([lower, upper])


def make_scene(truth: bool = True, **changes) -> Scene:
    vertices, faces = grid_mesh()
    centres = vertices[faces].mean(axis=1)
    left = centres[:, 0] < 3.0  # half the faces covered before, three quarters after
    after = left | (centres[:, 1] < 3.0)
    coverage = {
        "before/any": left,
        "before/downward": left,
        "after/any": after,
        "after/downward": left | (centres[:, 1] < 1.5),
    }
    tv, tf = grid_mesh(20)
    tc = tv[tf].mean(axis=1)
    truth_coverage = {"before/any": tc[:, 0] < 3.0, "after/any": tc[:, 0] < 4.5}
    fields = dict(
        vertices=vertices,
        faces=faces,
        coverage=coverage,
        truth_vertices=tv if truth else None,
        truth_faces=tf if truth else None,
        truth_coverage=truth_coverage if truth else {},
        waypoints=np.array(
            [[1.0, 1.0, 2.0, 0.0], [4.0, 4.0, 2.0, math.pi / 2], [5.0, 2.0, 1.5, 1.0]]
        ),
        waypoint_cameras=np.array(["downward", "forward", ""]),
        cameras=CAMERAS,
        survey_path=np.array([[0.0, 0.0, 2.0], [6.0, 0.0, 2.0], [6.0, 3.0, 2.0], [0.0, 3.0, 2.0]]),
        path=np.array([[0.0, 3.0, 2.0], [1.0, 1.0, 2.0], [4.0, 4.0, 2.0], [5.0, 2.0, 1.5]]),
        collisions=np.array([[5.0, 2.0, 1.5]]),
        title="synthetic",
    )
    return Scene(**(fields | changes))


# -- the Scene checks itself ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"vertices": np.zeros((5, 2))}, r"vertices must be an \(n, 3\) array; got shape \(5, 2\)"),
        ({"vertices": np.full((900, 3), np.nan)}, "vertices has 900 rows that are not finite"),
        ({"faces": np.array([[0, 1, 9999]])}, "faces holds vertex index 9999, out of range"),
        ({"faces": np.array([[0.0, 1.0, 2.0]])}, "faces must hold integer vertex indices"),
        ({"faces": np.zeros((0, 3), np.int64)}, r"faces must be a non-empty \(m, 3\) array"),
        ({"coverage": {"after/any": np.ones(7, bool)}}, r"coverage\['after/any'\] must be a"),
        ({"coverage": {"after": np.ones(1682, bool)}}, "layer 'after' must be named"),
        ({"coverage": {"after/any": np.ones(1682)}}, "dtype float64"),
        ({"truth_faces": None}, "truth_vertices and truth_faces come together"),
        ({"truth_coverage": {"during/any": np.ones(722, bool)}}, "layer 'during/any' has no"),
        ({"waypoints": np.zeros((3, 3))}, r"waypoints must be an \(n, 4\) array"),
        ({"waypoint_cameras": np.array(["downward"])}, "one name per way point"),
        ({"waypoint_cameras": np.array(["up", "", ""])}, r"waypoint_cameras\[0\] is 'up'"),
        ({"cameras": {"downward": (0.0, 50.0, -90.0), "forward": (60, 50, 0)}}, "fov_h_deg=0.0"),
        ({"cameras": {"downward": (66, 52)}}, r"cameras\['downward'\] must be \(fov_h_deg"),
        ({"path": np.array([[0.0, 0.0, np.inf]])}, "path has 1 rows that are not finite"),
        ({"collisions": np.zeros((2, 2))}, r"collisions must be an \(n, 3\) array"),
        ({"title": 3}, "title must be a str"),
    ],
)
def test_a_bad_scene_is_a_value_error_naming_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        make_scene(**changes)


def test_truth_layers_need_a_truth_mesh():
    with pytest.raises(ValueError, match="truth_coverage has layers .* but there is no truth mesh"):
        make_scene(truth=False, truth_coverage={"after/any": np.ones(722, bool)})


def test_a_scene_s_arrays_are_read_only_copies():
    vertices, faces = grid_mesh()
    scene = make_scene(vertices=vertices)
    vertices[0, 0] = 99.0
    assert scene.vertices[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        scene.coverage["after/any"][0] = False


# -- save and load --------------------------------------------------------------------------------


@pytest.mark.parametrize("truth", [True, False])
def test_save_then_load_gives_the_same_scene(tmp_path, truth):
    scene = make_scene(truth=truth)
    path = scene.save(tmp_path / "result")
    assert path == tmp_path / "result" / "scene.npz"
    loaded = Scene.load(tmp_path / "result")
    assert loaded == scene
    assert list(loaded.coverage) == list(LAYERS)
    assert loaded.cameras == CAMERAS
    assert loaded != make_scene(truth=truth, title="another")
    assert loaded != make_scene(truth=not truth)


def test_load_names_a_missing_folder_or_scene(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such result folder") as missing:
        Scene.load(tmp_path / "nowhere")
    assert missing.value.filename == str(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="no scene.npz here") as empty:
        Scene.load(tmp_path)
    assert empty.value.filename == str(tmp_path / "scene.npz")
    (tmp_path / "scene.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="is not a scene written by Scene.save"):
        Scene.load(tmp_path)
    np.savez(tmp_path / "scene.npz", meta=np.array('{"format": "other/9"}'))
    with pytest.raises(ValueError, match="holds format 'other/9'"):
        Scene.load(tmp_path)


# -- the page -------------------------------------------------------------------------------------


def test_the_page_holds_plotly_and_every_trace(tmp_path):
    out = write_html(make_scene(), tmp_path / "sub" / "v.html")
    assert out == tmp_path / "sub" / "v.html"
    text = out.read_text(encoding="utf-8")
    assert "plotly.js v" in text and "<script src=" not in text  # inlined: works offline
    names = ["believed mesh", "true mesh", "survey path", "re-observation path", "way points"]
    names += ["headings", "frusta: downward", "frusta: forward", "collision"]
    for name in names:
        assert f'"name":"{name}"' in text, name
    for layer in LAYERS:
        assert f'"label":{json.dumps(layer.replace("/", " · "))}' in text, layer
    assert PATH_COLOUR in text
    # the layer shown first is after/any, titled with its area ratios: 3/4 of the believed
    # square, 14 of the truth's 19 columns of cells
    title = "after/any: 75.0 % of the believed area covered, 73.7 % of the true area"
    assert title in text.replace("\\u002f", "/")


def _figure(text: str) -> tuple[list[dict], dict]:
    """The data and layout of the page's ``Plotly.newPlot(id, data, layout, config)``."""
    call = text[text.rindex("Plotly.newPlot(") + len("Plotly.newPlot(") :]
    rest = call[call.index(",") + 1 :].lstrip()
    decoder = json.JSONDecoder()
    data, end = decoder.raw_decode(rest)
    layout, _ = decoder.raw_decode(rest[end:].lstrip().removeprefix(",").lstrip())
    return data, layout


def test_each_button_colours_both_meshes_by_its_layer(tmp_path):
    scene = make_scene()
    data, layout = _figure(write_html(scene, tmp_path / "v.html").read_text(encoding="utf-8"))
    assert [d["type"] for d in data[:2]] == ["mesh3d", "mesh3d"]
    assert {d["scene"] for d in data[2:]} == {"scene", "scene2"}
    (menu,) = layout["updatemenus"]
    assert menu["active"] == list(scene.coverage).index("after/any")
    for button, layer in zip(menu["buttons"], scene.coverage, strict=True):
        restyle, relayout, traces = button["args"]
        believed, truth = restyle["intensity"]
        assert traces == [0, 1]
        assert believed == scene.coverage[layer].astype(int).tolist()
        if layer in scene.truth_coverage:
            assert truth == scene.truth_coverage[layer].astype(int).tolist()
        else:  # unknown on the truth: grey, the colour scale's middle
            assert set(truth) == {0.5}
        assert relayout["title.text"].startswith(f"synthetic<br><sup>{layer}: ")


def test_a_page_without_truth_has_one_scene(tmp_path):
    text = write_html(make_scene(truth=False), tmp_path / "v.html").read_text(encoding="utf-8")
    assert '"name":"believed mesh"' in text and '"name":"true mesh"' not in text
    assert '"scene2"' not in text


# -- the command line -----------------------------------------------------------------------------


def _area_ratio(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return float(areas[mask].sum() / areas.sum())


def test_replan_mission_out_then_replan_view(tmp_path, capsys):
    out = tmp_path / "tank"
    assert cli.main(["mission", "--terrain", "tank", "--profile", "ideal", "--out", str(out)]) == 0
    table = pd.read_csv(out / "table.csv")
    assert list(table["phase"]) == ["initial", "reobservation"]
    waypoints = pd.read_csv(out / "waypoints.csv")
    assert list(waypoints.columns) == ["x_m", "y_m", "z_m", "yaw_deg", "camera"]
    assert len(waypoints) == table["waypoints"].iloc[1] > 0
    assert waypoints["yaw_deg"].abs().max() <= 180.0

    scene = Scene.load(out)
    cameras = ("any", "forward", "downward")
    assert list(scene.coverage) == [f"{p}/{c}" for p in ("before", "after") for c in cameras]
    assert list(scene.truth_coverage) == list(scene.coverage)
    np.testing.assert_allclose(scene.waypoints[:, :3], waypoints[["x_m", "y_m", "z_m"]])
    assert list(scene.waypoint_cameras) == list(waypoints["camera"])
    # the layers are the table's coverage: area ratios on the believed mesh and on the truth
    for phase, row in (("before", 0), ("after", 1)):
        got = _area_ratio(scene.vertices, scene.faces, scene.coverage[f"{phase}/any"])
        assert got == pytest.approx(table["coverage"].iloc[row], abs=1e-9)
        mask = scene.truth_coverage[f"{phase}/any"]
        truth = _area_ratio(scene.truth_vertices, scene.truth_faces, mask)
        assert truth == pytest.approx(table["coverage_truth"].iloc[row], abs=1e-9)
    for camera in cameras:  # coverage only grows, and a camera's faces are covered faces
        before, after = scene.coverage[f"before/{camera}"], scene.coverage[f"after/{camera}"]
        assert not (before & ~after).any()
        assert not (after & ~scene.coverage["after/any"]).any()
    # the re-observation starts where the survey ended; with errors off it flies through its
    # way points, each of which it images from
    np.testing.assert_allclose(scene.path[0], scene.survey_path[-1])
    nearest = np.linalg.norm(scene.waypoints[:, None, :3] - scene.path[None], axis=2).min(axis=1)
    assert nearest.max() < 1e-6
    assert scene.collisions.shape == (0, 3)

    page = out / "v.html"
    assert cli.main(["view", str(out), "--html", str(page)]) == 0
    assert f"wrote {page}" in capsys.readouterr().out
    assert '"name":"re-observation path"' in page.read_text(encoding="utf-8")
    assert cli.main(["view", str(out)]) == 0
    assert (out / "view.html").is_file()


@pytest.fixture(scope="module")
def tank_mission(load_terrain):
    """The tank, and the paper planner's mission on it with errors off."""
    import planners

    tank = load_terrain("tank")
    config = MissionConfig.paper(survey_pattern="credited")
    return tank, run_mission(tank, planners.make("paper"), TRI_TON, config, seed=0)


def test_a_collision_is_drawn_where_the_last_image_before_it_was_taken(tank_mission):
    tank, result = tank_mission
    reobserved = result.images[len(result.survey.images) :]
    hit = reobserved[4]  # pretend the hull touched half a second after the fifth image
    crashed = dataclasses.replace(result.rounds[0], collision_time_s=hit.time_s + 0.5)
    scene = scene_from_mission(dataclasses.replace(result, rounds=(crashed,)), tank, TRI_TON)
    np.testing.assert_array_equal(scene.collisions, [hit.true_pose[:3]])
    assert scene.title.endswith("(collided)")
    assert scene_from_mission(result, tank, TRI_TON).collisions.shape == (0, 3)


def test_a_scene_needs_the_mission_s_own_terrain(tank_mission):
    tank, result = tank_mission
    with pytest.raises(ValueError, match="terrain 'other' is not the mission's \\('tank'\\)"):
        scene_from_mission(result, dataclasses.replace(tank, name="other"), TRI_TON)


def test_replan_view_names_a_missing_result(tmp_path, capsys):
    assert cli.main(["view", str(tmp_path / "nowhere")]) == 1
    assert f"cannot use {tmp_path / 'nowhere'}: no such result folder" in capsys.readouterr().err
    assert cli.main(["view", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert f"cannot use {tmp_path / 'scene.npz'}: no scene.npz here" in err


# -- in the browser -------------------------------------------------------------------------------


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _hex_rgb(colour: str) -> np.ndarray:
    return np.array([int(colour[k : k + 2], 16) for k in (1, 3, 5)])


def test_chromium_draws_the_mesh_and_the_path(tmp_path):
    if view.find_chromium() is None:
        if _on_ci():
            pytest.fail("CI is set but no Chromium is on PATH: `apt-get install chromium`")
        pytest.skip("no Chromium on PATH (apt-get install chromium; make test installs it)")
    from PIL import Image

    page = write_html(make_scene(), tmp_path / "v.html")
    png = view.screenshot(page, tmp_path / "v.png", window_px=(1200, 700))
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int64)
    assert rgb.shape == (700, 1200, 3)
    plot = rgb[150:650].reshape(-1, 3)  # below the title and buttons
    # (a) WebGL drew: not one background with a little text, as where it cannot (plotly then
    # says "WebGL is not supported" on grey: ~240 colours, 2 % of pixels off the background)
    colours, counts = np.unique(plot, axis=0, return_counts=True)
    background = colours[counts.argmax()]
    assert (np.abs(plot - background).max(axis=1) > 10).mean() > 0.15
    assert len(colours) > 500
    # the mesh in both coverage colours (shaded: only their hue is sure)
    covered = plot[:, 2] - plot[:, 0] > 60
    uncovered = plot[:, 0] - plot[:, 2] > 80
    assert covered.sum() > 5_000 and uncovered.sum() > 5_000
    # (b) the re-observation path in its colour
    near_path = np.abs(plot - _hex_rgb(PATH_COLOUR)).max(axis=1) <= 40
    assert near_path.sum() > 60


def _damaged(folder, **meta_changes) -> None:
    """A scene.npz in ``folder`` whose meta has ``meta_changes``."""
    make_scene().save(folder)
    arrays = dict(np.load(folder / view.SCENE_FILE))
    meta = json.loads(str(arrays["meta"])) | meta_changes
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(folder / view.SCENE_FILE, **arrays)


@pytest.mark.parametrize(
    "meta, message",
    [
        ({"layers": "coverage"}, r"holds a damaged scene: 'str' object has no attribute 'items'"),
        ({"cameras": ["forward"]}, r"holds a damaged scene: 'list' object has no attribute"),
        ({"cameras": {"forward": "wide"}}, r"holds a damaged scene: could not convert string"),
        ({"waypoint_cameras": ["forward"]}, r"holds a damaged scene: Scene: waypoint_cameras must"),
    ],
)
def test_load_names_the_file_of_a_damaged_scene(tmp_path, meta, message):
    """Before, a meta field of the wrong kind was an AttributeError traceback, or the Scene's
    own error without the file."""
    _damaged(tmp_path, **meta)
    with pytest.raises(ValueError, match=rf"{tmp_path / 'scene.npz'} {message}"):
        Scene.load(tmp_path)


def test_replan_view_of_a_truncated_or_foreign_scene_is_one_error_line(tmp_path, capsys):
    """Before, a truncated archive was a zipfile.BadZipFile traceback, and a text file was
    numpy's advice to load it with allow_pickle."""
    make_scene().save(tmp_path)
    whole = (tmp_path / "scene.npz").read_bytes()
    for content in (whole[:3000], b"hello\n"):
        (tmp_path / "scene.npz").write_bytes(content)
        assert cli.main(["view", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [
            f"replan: error: {tmp_path / 'scene.npz'} is not a scene written by Scene.save: "
            "not an .npz archive (a zip file)"
        ]
    np.savez(tmp_path / "scene.npz", other=np.zeros(3))
    assert cli.main(["view", str(tmp_path)]) == 2
    assert "is not a scene written by Scene.save: it lacks 'meta'" in capsys.readouterr().err


def test_replan_view_html_into_a_folder_is_named(tmp_path, capsys):
    """Before: 'cannot use .../.out.123.abc.tmp -> .../out: Is a directory'."""
    make_scene().save(tmp_path)
    (tmp_path / "out").mkdir()
    assert cli.main(["view", str(tmp_path), "--html", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"replan: error: cannot use {tmp_path / 'out'}: is a folder; give the page's file name "
        "(e.g. view.html)"
    ]
