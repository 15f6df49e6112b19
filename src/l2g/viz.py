"""Figures: the one gripper marker every figure draws, the one colour of each simulator
outcome, matplotlib previews, meshcat pages.

:func:`gripper_segments` is the shared drawing of a grasp (GPNet's parallel_simple
gripper as line segments: the two fingers, the bar joining them and the approach
stem), used by the matplotlib previews and the meshcat scenes alike.
:data:`OUTCOME_COLOURS` colours a grasp by how it ended in simulation, in every figure
that shows outcomes (Figure 5.1, ``outcomes_by_object.png``, ``diagnostics.png``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from l2g import atomic
from l2g.geometry import quat_to_matrix

FINGER_LENGTH = 0.048      # m, along the gripper z axis
STEM_LENGTH = 0.05         # m, drawn above the bar
#: The colour of each simulator outcome (:data:`l2g.diagnostics.OUTCOMES`' names), in the
#: order the figures stack and list them: success green, the collisions red and brown,
#: a grasp that lifts the object and loses it orange, one that never touches it grey,
#: a timeout purple (matplotlib's tab10 colours).
OUTCOME_COLOURS = {"success": "#2ca02c", "collide_object": "#d62728", "collide_ground": "#8c564b",
                   "fallen": "#ff7f0e", "untouched": "#7f7f7f", "timeout": "#9467bd"}
COLOUR_WORDS = {"#2ca02c": "green", "#d62728": "red", "#8c564b": "brown", "#ff7f0e": "orange", "#7f7f7f": "grey",
                "#9467bd": "purple"}   # each colour in a word, for a page without a legend


def outcome_rgb(outcome: str) -> tuple[float, float, float]:
    """An outcome's colour (:data:`OUTCOME_COLOURS`) as an RGB triple in [0, 1]."""
    hexcol = OUTCOME_COLOURS[outcome].lstrip("#")
    return tuple(int(hexcol[i:i + 2], 16) / 255 for i in (0, 2, 4))


def outcome_key() -> str:
    """The colours in words, for a page without a legend: "green = success, red = ..."."""
    return ", ".join(f"{COLOUR_WORDS[c]} = {name.replace('_', ' ')}" for name, c in OUTCOME_COLOURS.items())


GREEN, RED = outcome_rgb("success"), outcome_rgb("collide_object")   # success, failure where no outcome is known
GREY = (0.5, 0.5, 0.5)


def gripper_segments(centers, quats, widths) -> np.ndarray:
    """(N, 4, 2, 3) line segments of N grasps: finger 1, finger 2, bar, stem (world frame)."""
    centers = np.asarray(centers, float).reshape(-1, 3)
    rot = quat_to_matrix(np.asarray(quats, float).reshape(-1, 4))
    half = np.asarray(widths, float).reshape(-1) / 2
    x, z = rot[:, :, 0], rot[:, :, 2]
    tip_lo = -FINGER_LENGTH / 2
    f1 = centers - half[:, None] * x
    f2 = centers + half[:, None] * x
    top = FINGER_LENGTH / 2
    segs = np.stack([
        np.stack([f1 + tip_lo * z, f1 + top * z], 1),
        np.stack([f2 + tip_lo * z, f2 + top * z], 1),
        np.stack([f1 + top * z, f2 + top * z], 1),
        np.stack([centers + top * z, centers + (top + STEM_LENGTH) * z], 1),
    ], 1)
    return segs


def plot_grasps(ax, mesh=None, cloud=None, centers=None, quats=None, widths=None, colors=None,
                title: str | None = None) -> None:
    """Draw an object (mesh wireframe-ish surface or cloud) and grasps on a 3D matplotlib axis."""
    if mesh is not None:
        ax.plot_trisurf(mesh.vertices[:, 0], mesh.vertices[:, 1], mesh.faces, mesh.vertices[:, 2],
                        color=(0.75, 0.75, 0.85), alpha=0.35, linewidth=0)
    if cloud is not None and len(cloud):
        ax.scatter(*np.asarray(cloud).T, s=1, c="k", alpha=0.5)
    if centers is not None and len(centers):
        segs = gripper_segments(centers, quats, widths)
        colors = [GREEN] * len(segs) if colors is None else colors
        for s, c in zip(segs, colors):
            for a, b in s:
                ax.plot(*np.stack([a, b]).T, color=c, linewidth=0.8)
    ax.set_box_aspect((1, 1, 1))
    lim = 0.09
    ax.set_xlim(-lim, lim); ax.set_ylim(-lim, lim); ax.set_zlim(0, 2 * lim)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=8)


def grid_figure(n: int, cols: int = 4, size: float = 3.0):
    import matplotlib.pyplot as plt
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(cols * size, rows * size))
    axes = [fig.add_subplot(rows, cols, i + 1, projection="3d") for i in range(n)]
    return fig, axes


FIGURE_SIZE = (1200, 900)  # screenshot size (pixels) of a meshcat page
LABEL_HEIGHT = 0.018       # m, height of an object's label in a meshcat scene


def grid_layout(n: int, aspect: float = FIGURE_SIZE[0] / FIGURE_SIZE[1]) -> tuple[int, int]:
    """(columns, rows) of the grid of n square cells that shows them largest in a view of
    the given aspect (width / height)."""
    n = max(n, 1)

    def rank(cols: int):
        rows = -(-n // cols)
        return min(aspect / cols, 1 / rows), -cols * rows  # cell size, then fewer empty cells
    cols = max(range(1, n + 1), key=rank)
    return cols, -(-n // cols)


def _label_texture(text: str, height_px: int = 48):
    """A PNG of `text` (black on white) for a meshcat label; returns (png bytes, width / height)."""
    import io

    from PIL import Image, ImageDraw, ImageFont
    try:
        font = ImageFont.truetype("DejaVuSans.ttf", int(height_px * 0.7))
    except OSError:  # no DejaVu font: PIL's built-in one
        font = ImageFont.load_default()
    width = int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(text, font=font)) + height_px // 2
    img = Image.new("RGB", (width, height_px), "white")
    ImageDraw.Draw(img).text((height_px // 4, height_px // 2), text, fill="black", font=font, anchor="lm")
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue(), width / height_px


def _quiet_visualizer():
    """meshcat's Visualizer without its "You can open the visualizer by visiting" print
    (the page is written to a file; the server it names is stopped at once)."""
    import contextlib
    import io

    import meshcat
    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer()


def close_visualizer(vis) -> None:
    """Stop the local meshcat server a Visualizer started and close its socket."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None:
        proc.kill()
        proc.wait()
    vis.window.zmq_socket.close(linger=0)


def meshcat_scene(items: list[dict]):
    """A meshcat Visualizer holding the items in a labelled grid, framed by its camera.

    Each item: ``name`` and any of ``mesh`` (trimesh), ``cloud`` (P,3), ``centers`` /
    ``quats`` / ``widths`` (grasps), ``colors`` (one RGB triple per grasp) and ``label``
    (text under the object; default the name, "" for none).  The grid stands upright (columns along x,
    rows along z) and the camera looks at it from the front, slightly from above, at the
    distance where the grid fills the view; cells are as large as the largest object
    plus room for its grasps and label.  Starts meshcat's local server (loopback):
    call ``.static_html()`` for a standalone page, then :func:`close_visualizer`.
    """
    import meshcat.geometry as mg
    import meshcat.transformations as mt

    vis = _quiet_visualizer()
    sizes = [np.ptp(np.asarray(it["mesh"].vertices if it.get("mesh") is not None else it.get("cloud", np.zeros((1, 3)))),
                    axis=0) for it in items] or [np.zeros(3)]
    width = max(max(s[0], s[1]) for s in sizes) + 0.06         # grasps reach past the object
    height = max(s[2] for s in sizes) + 0.03 + 2 * LABEL_HEIGHT  # the label goes below it
    cols, rows = grid_layout(len(items), FIGURE_SIZE[0] / FIGURE_SIZE[1] * height / width)
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.86, 0.88, 0.92])
    for i, item in enumerate(items):
        row, col = divmod(i, cols)
        root = vis[f"scene/{item['name']}"]
        # Centred on the world origin: meshcat's orbit controls always look at the origin.
        root.set_transform(mt.translation_matrix([(col - (cols - 1) / 2) * width, 0,
                                                  ((rows - 1) / 2 - row) * height - height / 2 + 2 * LABEL_HEIGHT]))
        if item.get("mesh") is not None:
            m = item["mesh"]
            root["mesh"].set_object(mg.TriangularMeshGeometry(np.asarray(m.vertices), np.asarray(m.faces)),
                                    mg.MeshLambertMaterial(color=0xb0b0c8, opacity=0.6, transparent=True))
        if item.get("cloud") is not None and len(item["cloud"]):
            pts = np.asarray(item["cloud"], np.float32).T
            root["cloud"].set_object(mg.PointCloud(pts, np.tile([[0.1], [0.1], [0.1]], pts.shape[1]).astype(np.float32),
                                                   size=0.002))
        if item.get("centers") is not None and len(item["centers"]):
            segs = gripper_segments(item["centers"], item["quats"], item["widths"])
            colors = item.get("colors") or [GREEN] * len(segs)
            # One LineSegments object per colour keeps the page small.
            for rgb in sorted({tuple(c) for c in colors}):
                sel = [s for s, c in zip(segs, colors) if tuple(c) == rgb]
                pts = np.concatenate([s.reshape(-1, 3) for s in sel]).T.astype(np.float32)
                hexcol = round(rgb[0] * 255) << 16 | round(rgb[1] * 255) << 8 | round(rgb[2] * 255)
                root[f"grasps_{hexcol:06x}"].set_object(mg.LineSegments(mg.PointsGeometry(pts),
                                                                        mg.LineBasicMaterial(color=hexcol)))
        if item.get("label", item["name"]):
            png, ratio = _label_texture(item.get("label", item["name"]))
            label_w = min(LABEL_HEIGHT * ratio, width * 0.9)
            root["label"].set_object(mg.Box([label_w, 0.001, label_w / ratio]),
                                     mg.MeshBasicMaterial(map=mg.ImageTexture(image=mg.PngImage(png))))
            root["label"].set_transform(mt.translation_matrix([0, -0.05, -LABEL_HEIGHT]))
    # Camera: in front (world -y), 12 degrees above, at the distance where the grid fills
    # the view.  The offset is in meshcat's y-up camera frame (x right, y up, z to the viewer).
    half_h = max(rows * height / 2, cols * width / 2 * FIGURE_SIZE[1] / FIGURE_SIZE[0])
    distance = 1.2 * half_h / np.tan(np.radians(75 / 2))  # meshcat's default camera: 75 deg vertical
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [0.0, distance * np.sin(np.radians(12)), distance * np.cos(np.radians(12))])
    return vis


def write_meshcat_html(items: list[dict], path: str | Path, title: str | None = None) -> Path:
    """A self-contained meshcat page (no server needed to open it) of the items;
    `title` is shown over the scene's top left corner."""
    import html as html_lib
    import itertools
    import uuid
    from unittest import mock

    import meshcat.geometry  # noqa: F401  (its import-time defaults draw uuids too)

    # meshcat names every geometry and material by a time-based uuid1, so the same
    # scene would give another page on every run; numbered names keep it byte-stable.
    numbers = itertools.count(1)
    with mock.patch.object(uuid, "uuid1", lambda: uuid.UUID(int=next(numbers))):
        vis = meshcat_scene(items)
    try:
        page = vis.static_html()
    finally:
        close_visualizer(vis)
    if title:
        banner = ('<div style="position:absolute;top:8px;left:12px;z-index:10;font:16px sans-serif;'
                  f'background:rgba(255,255,255,0.8);padding:4px 8px">{html_lib.escape(title)}</div>')
        page = page.replace("<body>", "<body>" + banner, 1)
    return atomic.write_text(path, page)


CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
HIDE_CONTROLS = "<style>.dg.ac, .dg.main { display: none !important; }</style>"   # meshcat's dat.GUI bar


def find_chromium() -> str | None:
    """The headless browser that renders meshcat pages (Debian's `chromium`), or None."""
    import shutil
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


def screenshot(page: str | Path, png: str | Path, size: tuple[int, int] = FIGURE_SIZE,
               timeout: float = 120) -> Path:
    """A PNG of a local HTML page as headless Chromium renders it (WebGL via SwiftShader).

    Raises FileNotFoundError when no Chromium is installed, RuntimeError when it fails.
    """
    import subprocess
    import tempfile

    browser = find_chromium()
    if browser is None:
        raise FileNotFoundError("chromium is not installed (as root: apt-get install -y chromium)")
    png = Path(png).resolve()
    with atomic.atomic_path(png) as tmp, tempfile.TemporaryDirectory(prefix="l2g-chromium-") as profile:
        tmp.unlink()      # Chromium writes the temporary itself: it should not find one there
        cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
               "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--disable-quic", "--no-first-run", f"--user-data-dir={profile}",
               f"--window-size={size[0]},{size[1]}", "--hide-scrollbars", "--virtual-time-budget=5000",
               f"--screenshot={tmp}", Path(page).resolve().as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if not tmp.is_file():
            tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"chromium wrote no screenshot of {page} (exit {r.returncode}): {tail}")
    return png


def foreground_fraction(png: str | Path, tolerance: int = 12) -> float:
    """Share of an image's pixels that differ from their row's background colour.

    A row's background is its most frequent colour; a pixel differs when any channel is
    more than `tolerance` (0-255) away from it.  A blank page (or a vertical gradient) gives 0.
    """
    from PIL import Image
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    differing = 0
    for row in img:
        colours, counts = np.unique(row, axis=0, return_counts=True)
        background = colours[np.argmax(counts)]
        differing += int((np.abs(row - background).max(axis=1) > tolerance).sum())
    return differing / (img.shape[0] * img.shape[1])


def matplotlib_preview(items: list[dict], png: str | Path, title: str) -> Path:
    """The fallback preview where no browser can photograph the page: a matplotlib grid."""
    import matplotlib.pyplot as plt
    fig, axes = grid_figure(len(items))
    for ax, it in zip(axes, items):
        plot_grasps(ax, cloud=it.get("cloud"), centers=it.get("centers"), quats=it.get("quats"),
                    widths=it.get("widths"), colors=it.get("colors"), title=it.get("label", it["name"]))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic.save_figure(fig, png, dpi=90)
    plt.close(fig)
    return Path(png)


def write_figure(items: list[dict], html: str | Path, png: str | Path, title: str) -> str:
    """A meshcat page of the items and its PNG preview; returns how the PNG was made.

    The preview is a headless-Chromium screenshot of the page ("screenshot").  Without
    Chromium it says so and draws a matplotlib grid instead, titled as such ("matplotlib").
    """
    import tempfile

    write_meshcat_html(items, html, title=title)
    try:
        # The picture of the scene, without meshcat's "Open Controls" bar (the page keeps it).
        with tempfile.TemporaryDirectory(prefix="l2g-figure-") as tmp:
            bare = Path(tmp) / Path(html).name
            bare.write_text(Path(html).read_text().replace("</head>", HIDE_CONTROLS + "</head>", 1))
            screenshot(bare, png)
        return "screenshot"
    except (FileNotFoundError, RuntimeError) as exc:
        print(f"figure: {exc}; {png} is a matplotlib drawing, not a screenshot of {Path(html).name}")
        matplotlib_preview(items, png, f"{title}\n(matplotlib preview: no browser screenshot of the meshcat page)")
        return "matplotlib"
