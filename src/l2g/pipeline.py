"""Runs one stage notebook with papermill and renders the executed copy to HTML.

    python -m l2g.pipeline notebooks/01_data_preparation.ipynb prepare [--out DIR] [-p run l2g_deco]

The executed notebook and its HTML go to ``<DIR>/<name>.{ipynb,html}`` (dvc.yaml:
``reports/<benchmark>/notebooks``).  The pages of a folder share one stylesheet,
``<DIR>/style.css``, and an output image that is byte for byte a file the stage wrote under
``<DIR>/..`` (``reports/<benchmark>/``, e.g. ``figures/*.png``) links that file instead of
holding a base64 copy: :func:`share_assets`, which :func:`relink` applies to a page
already rendered.  An image that stays embedded is stored as a 256-colour palette PNG
where that is smaller (:func:`palette_png`): a page shows its plots, the figure files
keep their full colours.
A failing cell fails the command (exit code 1) after the partial notebook is saved.

In the terminal a stage shows what its notebook prints, its progress bars (as text)
and, at the end, one line: ``stage <name>: done in <s> s | <summary>``, where
<summary> is the last line the notebook printed that starts with ``summary:`` (the
convention: a stage notebook's last cell prints its key figure so).  The kernel talks
to papermill over local IPC sockets, not TCP.
"""
from __future__ import annotations

import argparse
import base64
import binascii
import hashlib
import io
import os
import re
import shutil
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

from l2g.atomic import write_text

OUT_DIR = Path("reports/notebooks")
SUMMARY_PREFIX = "summary:"
#: The stylesheet the pages of one notebooks folder share (nbconvert's, ~260 kB).
STYLESHEET = "style.css"
#: Files an embedded image may be a copy of (by suffix).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif")

# Run in the kernel before the notebook: tqdm.auto would draw ipywidgets, which a batch
# run has no frontend to show; text bars reach the terminal (and the notebook) instead.
KERNEL_SETUP = "import tqdm.auto, tqdm.std; tqdm.auto.tqdm = tqdm.std.tqdm; tqdm.auto.trange = tqdm.std.trange"


class _Echo:
    """Writes the kernel's stream output through to a terminal stream, holding back the
    ``summary:`` lines (the stage's last line repeats them)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        kept = [line for line in text.splitlines(keepends=True) if not line.startswith(SUMMARY_PREFIX)]
        self.stream.write("".join(kept))

    def flush(self) -> None:
        self.stream.flush()


def _engine():
    """A papermill engine whose kernel uses IPC transport, gets KERNEL_SETUP and is not
    interrupted on shutdown (``Engine.kernel_manager_class``), whose client accepts the
    comm that dash (imported by open3d) opens to find a frontend, and which merges each
    cell's stream outputs (a progress bar is stored at its last state)."""
    from jupyter_client.manager import AsyncKernelManager
    from papermill.clientwrap import PapermillNotebookClient
    from papermill.engines import NBClientEngine
    from traitlets import CaselessStrEnum, default

    class IPCKernelManager(AsyncKernelManager):
        transport = CaselessStrEnum(["tcp", "ipc"], default_value="ipc")

        @default("ip")
        def _ip_default(self) -> str:  # the sockets live in a private temporary folder
            self._socket_dir = tempfile.mkdtemp(prefix="l2g-kernel-")
            return os.path.join(self._socket_dir, "kernel")

        def cleanup_ipc_files(self) -> None:
            super().cleanup_ipc_files()
            if getattr(self, "_socket_dir", None):
                shutil.rmtree(self._socket_dir, ignore_errors=True)

        async def _async_interrupt_kernel(self) -> None:
            # jupyter_client sends SIGINT before every shutdown request; the kernel has
            # finished the notebook by then, and the signal only makes it log
            # "KeyboardInterrupt caught in kernel" (on stderr) when it lands mid-poll.
            if not self.shutting_down:
                await super()._async_interrupt_kernel()

    class Client(PapermillNotebookClient):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            # dash's Jupyter support asks the frontend for its address; there is none.
            self.comm_open_handlers["dash"] = lambda msg: None

    class Engine(NBClientEngine):
        @classmethod
        def execute_managed_notebook(cls, nb_man, kernel_name, **kwargs):
            kwargs = {k: v for k, v in kwargs.items() if k not in ("input_path", "timeout", "startup_timeout")}
            kwargs.pop("start_timeout", None), kwargs.pop("execution_timeout", None)
            return Client(nb_man, kernel_name=kernel_name, kernel_manager_class=IPCKernelManager,
                          extra_arguments=[f"--IPKernelApp.exec_lines={KERNEL_SETUP}"],
                          startup_timeout=60, coalesce_streams=True, **kwargs).execute()

    Engine.kernel_manager_class = IPCKernelManager
    return Engine


def summary_line(notebook) -> str | None:
    """The last printed line of an executed notebook that starts with ``summary:``."""
    found = None
    for cell in notebook.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream" and out.get("name") == "stdout":
                for line in "".join(out.get("text", "")).splitlines():
                    if line.startswith(SUMMARY_PREFIX):
                        found = line[len(SUMMARY_PREFIX):].strip()
    return found


def _image_files(root: Path, since: float | None) -> dict[int, list[Path]]:
    """The image files under ``root`` (modified at or after ``since``, where given), by size;
    hidden ones (an atomic write's temporary) left out."""
    found: dict[int, list[Path]] = {}
    if not root.is_dir():
        return found
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            if name.startswith(".") or not name.lower().endswith(IMAGE_SUFFIXES):
                continue
            path = Path(dirpath) / name
            stat = path.stat()
            if since is None or stat.st_mtime >= since:
                found.setdefault(stat.st_size, []).append(path)
    return found


def _same_file(data: bytes, candidates: list[Path], root: Path) -> Path | None:
    """The first of ``candidates`` holding exactly ``data``: figures/ first, then the
    shallowest, then by name."""
    def order(path: Path):
        rel = path.relative_to(root).parts
        return (rel[0] != "figures", len(rel), rel)
    for path in sorted(candidates, key=order):
        if path.read_bytes() == data:
            return path
    return None


def palette_png(data: bytes) -> bytes:
    """The opaque PNG ``data`` as a 256-colour palette PNG, where that is smaller, else
    ``data``.  A matplotlib plot drawn so (antialiased lines, a few colours) looks the same
    at a third of the bytes (a training page's curves: 174 to 64 kB); an image with
    transparency, or one that is not a PNG, is left as it is."""
    from PIL import Image
    try:
        image = Image.open(io.BytesIO(data))
        image.load()
    except Exception:           # not an image PIL reads: leave it to the browser
        return data
    if image.format != "PNG" or image.mode == "P":
        return data
    if "A" in image.getbands() and image.getchannel("A").getextrema()[0] < 255:
        return data
    palette = image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT,
                                            dither=Image.Dither.NONE)
    out = io.BytesIO()
    palette.save(out, format="PNG", optimize=True)
    return out.getvalue() if out.tell() < len(data) else data


def _stylesheet(folder: Path, css: str) -> str:
    """Puts ``css`` in the folder's shared stylesheet and returns its name: STYLESHEET,
    unless that file holds another stylesheet (a page rendered by another nbconvert), then a
    name of its own, ``style-<hash>.css``, so that no page's look changes under it."""
    path = folder / STYLESHEET
    if path.is_file() and path.read_text(encoding="utf-8") != css:
        path = folder / f"style-{hashlib.sha256(css.encode()).hexdigest()[:10]}.css"
    if not (path.is_file() and path.read_text(encoding="utf-8") == css):
        write_text(path, css)
    return path.name


def share_assets(html: str, page: str | Path, root: str | Path | None = None,
                 since: float | None = None) -> str:
    """The nbconvert page ``html`` (to be written at ``page``) made to share what it would
    otherwise copy.  The stylesheets of its <head> go to one file in the page's folder
    (:func:`_stylesheet`), linked where the first of them was (the cascade's order kept).
    An embedded ``data:image/...;base64`` image that is byte for byte a file under ``root``
    (default: the folder above the page's, reports/<benchmark>/) becomes a relative link to
    that file; with ``since`` (a time.time()) only files modified since then count, those
    the stage wrote, so a page never shows another stage's later file.  Other images stay
    embedded, PNGs as :func:`palette_png` gives them.

    nbconvert offers neither: its lab template inlines every stylesheet (``include_css``),
    ``HTMLExporter.embed_images`` concerns markdown images only, and an output links its
    image only through ``output.metadata.filenames``, which a page rendered before cannot
    get.  So this edits the page through BeautifulSoup, as HTMLExporter itself finishes
    its pages (alt texts, tabindex), and applies as well to a page rendered before
    (:func:`relink`)."""
    from bs4 import BeautifulSoup

    page = Path(page)
    root = Path(root) if root is not None else page.parent.parent
    soup = BeautifulSoup(html, features="html.parser")
    styles = soup.head.find_all("style", recursive=False) if soup.head else []
    if styles:
        css = "\n".join(style.string or "" for style in styles)
        link = soup.new_tag("link", rel="stylesheet", href=_stylesheet(page.parent, css))
        styles[0].replace_with(link)
        for style in styles[1:]:
            style.decompose()
    files = None
    for img in soup.find_all("img", src=re.compile(r"^data:image/[\w.+-]+;base64,")):
        try:
            data = base64.b64decode("".join(img["src"].split(",", 1)[1].split()), validate=True)
        except (binascii.Error, ValueError):
            continue
        if files is None:
            files = _image_files(root, since)
        same = _same_file(data, files.get(len(data), []), root)
        if same is not None:
            img["src"] = urllib.parse.quote(Path(os.path.relpath(same, page.parent)).as_posix())
        elif img["src"].startswith("data:image/png;"):
            smaller = palette_png(data)
            if smaller is not data:
                img["src"] = "data:image/png;base64," + base64.b64encode(smaller).decode()
    if styles:
        # A parse keeps one of the blank lines that follow a void element (the <link>): the
        # page parsed once more is what a later parse gives, so relink() then changes nothing.
        return str(BeautifulSoup(str(soup), features="html.parser"))
    return str(soup)


def relink(page: str | Path, root: str | Path | None = None) -> Path:
    """:func:`share_assets` applied to a page rendered before (any file under ``root`` counts);
    rewrites it, and returns its path."""
    page = Path(page)
    write_text(page, share_assets(page.read_text(encoding="utf-8"), page, root))
    return page


def render_page(notebook, page: str | Path, since: float | None = None) -> Path:
    """Renders the executed ``notebook`` (a NotebookNode) to the HTML file ``page``, sharing
    its stylesheet and linking its images as :func:`share_assets` does; returns ``page``."""
    import nbconvert

    # A cell tagged "hide-input" shows only its output (the report opens on its answer).
    exporter = nbconvert.HTMLExporter()
    exporter.register_preprocessor(nbconvert.preprocessors.TagRemovePreprocessor(
        remove_input_tags={"hide-input"}, enabled=True), enabled=True)
    html, _ = exporter.from_notebook_node(notebook)
    page = Path(page)
    page.parent.mkdir(parents=True, exist_ok=True)
    return write_text(page, share_assets(html, page, since=since))


def run_notebook(notebook: str | Path, name: str, parameters: dict | None = None,
                 out_dir: str | Path = OUT_DIR) -> Path:
    import nbformat
    import papermill
    from papermill.engines import papermill_engines

    papermill_engines.register("l2g", _engine())
    # open3d would start its WebRTC visualizer for a Jupyter frontend (and say so): there is none.
    os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    executed = out_dir / f"{name}.ipynb"
    started = time.time()
    try:
        papermill.execute_notebook(str(notebook), str(executed), parameters=parameters or {},
                                   engine_name="l2g", kernel_name="python3", progress_bar=False,
                                   log_output=False, stdout_file=_Echo(sys.stdout), stderr_file=_Echo(sys.stderr),
                                   cwd=str(Path.cwd()))
    finally:
        if executed.is_file():
            render_page(nbformat.read(executed, as_version=4), out_dir / f"{name}.html", since=started)
    return executed


def main(argv: list[str] | None = None) -> int:
    import nbformat

    parser = argparse.ArgumentParser(prog="python -m l2g.pipeline", description=__doc__.splitlines()[0])
    parser.add_argument("notebook")
    parser.add_argument("name")
    parser.add_argument("--out", default=str(OUT_DIR), help="folder of the executed notebook and its HTML")
    parser.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("KEY", "VALUE"))
    args = parser.parse_args(argv)
    if not Path(args.notebook).is_file():
        print(f"error: no notebook {args.notebook}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        # "-p seed 0" is the integer 0 (papermill passes the values as given).
        parameters = {k: int(v) if re.fullmatch(r"-?\d+", v) else v for k, v in args.parameter}
        executed = run_notebook(args.notebook, args.name, parameters, out_dir=args.out)
    except Exception as exc:  # papermill raises PapermillExecutionError with the cell's traceback
        print(f"error: notebook {args.notebook} failed: {str(exc).strip().splitlines()[-1] if str(exc).strip() else exc}",
              file=sys.stderr)
        return 1
    summary = summary_line(nbformat.read(executed, as_version=4))
    print(f"stage {args.name}: done in {time.perf_counter() - t0:.0f} s" + (f" | {summary}" if summary else ""),
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
