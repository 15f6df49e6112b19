"""Runs one stage notebook with papermill and renders the executed copy to HTML.

    python -m l2g.pipeline notebooks/01_data_preparation.ipynb prepare [--out DIR] [-p run l2g_deco]

The executed notebook and its HTML go to ``<DIR>/<name>.{ipynb,html}`` (dvc.yaml:
``reports/<benchmark>/notebooks``).
A failing cell fails the command (exit code 1) after the partial notebook is saved.

In the terminal a stage shows what its notebook prints, its progress bars (as text)
and, at the end, one line: ``stage <name>: done in <s> s | <summary>``, where
<summary> is the last line the notebook printed that starts with ``summary:`` (the
convention: a stage notebook's last cell prints its key figure so).  The kernel talks
to papermill over local IPC sockets, not TCP.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from l2g import atomic

OUT_DIR = Path("reports/notebooks")
SUMMARY_PREFIX = "summary:"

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


def run_notebook(notebook: str | Path, name: str, parameters: dict | None = None,
                 out_dir: str | Path = OUT_DIR) -> Path:
    import nbconvert
    import nbformat
    import papermill
    from papermill.engines import papermill_engines

    papermill_engines.register("l2g", _engine())
    # open3d would start its WebRTC visualizer for a Jupyter frontend (and say so): there is none.
    os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    executed = out_dir / f"{name}.ipynb"
    try:
        papermill.execute_notebook(str(notebook), str(executed), parameters=parameters or {},
                                   engine_name="l2g", kernel_name="python3", progress_bar=False,
                                   log_output=False, stdout_file=_Echo(sys.stdout), stderr_file=_Echo(sys.stderr),
                                   cwd=str(Path.cwd()))
    finally:
        if executed.is_file():
            # A cell tagged "hide-input" shows only its output (the report opens on its answer).
            exporter = nbconvert.HTMLExporter()
            exporter.register_preprocessor(nbconvert.preprocessors.TagRemovePreprocessor(
                remove_input_tags={"hide-input"}, enabled=True), enabled=True)
            html, _ = exporter.from_notebook_node(nbformat.read(executed, as_version=4))
            atomic.write_text(out_dir / f"{name}.html", html)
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
