"""Figure 5.1 as a reviewer sees it: a framed meshcat page and its headless-Chromium screenshot."""
import numpy as np
import psutil
import pytest
import trimesh
from PIL import Image

from l2g import viz
from l2g.viz import GREEN, RED, find_chromium, foreground_fraction, grid_layout, write_figure

needs_chromium = pytest.mark.skipif(
    find_chromium() is None,
    reason="no chromium on PATH: the browser test needs Debian's chromium (scripts/setup.sh installs it as root)")


def _items(n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    shapes = [trimesh.creation.box([0.08, 0.05, 0.12]), trimesh.creation.cylinder(0.035, 0.15),
              trimesh.creation.icosphere(radius=0.05)]
    items = []
    for i in range(n):
        mesh = shapes[i % 3].copy()
        mesh.apply_translation([0, 0, -mesh.bounds[0, 2]])
        cloud = mesh.sample(400, seed=i)
        quats = rng.normal(size=(15, 4))
        colors = [GREEN if ok else RED for ok in rng.random(15) < 0.6]
        items.append({"name": f"object_{i}", "mesh": mesh, "cloud": cloud, "centers": cloud[:15],
                      "quats": quats / np.linalg.norm(quats, axis=1, keepdims=True),
                      "widths": np.full(15, 0.06), "colors": colors,
                      "label": f"object_{i}: {sum(c == GREEN for c in colors)}/15 succeed"})
    return items


def _save(tmp_path, array) -> str:
    path = tmp_path / "image.png"
    Image.fromarray(np.asarray(array, np.uint8)).save(path)
    return str(path)


def test_foreground_fraction_counts_pixels_off_their_rows_background(tmp_path):
    gradient = np.repeat(np.linspace(0, 255, 60)[:, None, None], 80, axis=1).repeat(3, axis=2)
    assert foreground_fraction(_save(tmp_path, gradient)) == 0.0
    gradient[10:30, 20:40] = [200, 0, 0]  # 20 x 20 red square on 60 x 80
    assert foreground_fraction(_save(tmp_path, gradient)) == pytest.approx(400 / 4800)


def test_grid_layout_fits_every_object_in_a_landscape_view():
    for n in range(1, 31):
        cols, rows = grid_layout(n, aspect=4 / 3)
        assert cols * rows >= n and (cols - 1) * rows < n
        assert cols >= rows
    assert grid_layout(8, aspect=4 / 3) == (4, 2)


def test_meshcat_page_stops_its_server_and_is_self_contained(tmp_path):
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    page = viz.write_meshcat_html(_items(2), tmp_path / "page.html", title="two objects")
    after = {p.pid for p in psutil.Process().children(recursive=True) if p.status() != psutil.STATUS_ZOMBIE}
    assert after <= before, "meshcat's server outlived the page"
    html = page.read_text()
    assert "two objects" in html and "MeshCat.Viewer" in html and "127.0.0.1" not in html
    # the same scene gives the same page, byte for byte (meshcat's own names are time-based)
    again = viz.write_meshcat_html(_items(2), tmp_path / "again.html", title="two objects")
    assert again.read_bytes() == page.read_bytes()


@needs_chromium
def test_screenshot_of_the_page_shows_the_objects(tmp_path):
    html, png = tmp_path / "figure.html", tmp_path / "figure.png"
    assert write_figure(_items(8), html, png, "Figure 5.1 (test)") == "screenshot"
    assert Image.open(png).size == viz.FIGURE_SIZE
    covered = foreground_fraction(png)
    assert covered >= 0.08, f"only {covered:.1%} of the screenshot shows objects and grasps"
    # The same page without objects is (nearly) blank: the measure sees the scene, not the page.
    write_figure([], tmp_path / "empty.html", tmp_path / "empty.png", "empty")
    assert foreground_fraction(tmp_path / "empty.png") < 0.02


def test_without_chromium_the_preview_is_a_labelled_matplotlib_drawing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(viz, "find_chromium", lambda: None)
    png = tmp_path / "figure.png"
    assert write_figure(_items(2), tmp_path / "figure.html", png, "Figure 5.1 (test)") == "matplotlib"
    assert "chromium is not installed" in capsys.readouterr().out
    assert png.stat().st_size > 1000 and (tmp_path / "figure.html").is_file()


def test_one_colour_per_simulator_outcome():
    """Every simulator outcome has one colour, no two the same, named in words for the
    meshcat pages; its RGB triple is matplotlib's reading of it."""
    from matplotlib.colors import to_rgb

    from l2g.diagnostics import OUTCOMES
    assert list(viz.OUTCOME_COLOURS) == ["success", "collide_object", "collide_ground", "fallen", "untouched",
                                         "timeout"]
    assert set(viz.OUTCOME_COLOURS) == set(OUTCOMES.values())
    assert len(set(viz.OUTCOME_COLOURS.values())) == len(viz.OUTCOME_COLOURS)
    for name, colour in viz.OUTCOME_COLOURS.items():
        assert viz.outcome_rgb(name) == pytest.approx(to_rgb(colour))
    assert viz.outcome_key().startswith("green = success, red = collide object, brown = collide ground")
    assert GREEN == viz.outcome_rgb("success") and RED == viz.outcome_rgb("collide_object")
