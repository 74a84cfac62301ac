"""Look at a playback without a screen: a headless rerun viewer, its screenshots, the web viewer.

rerun-sdk 0.41's viewer runs offscreen (``rerun --headless``, an
``egui_kittest`` harness) and answers :class:`rerun.experimental.ViewerClient`
over gRPC: :func:`screenshot_playback` opens a recording in it and saves PNG
screenshots of the whole viewer as it opens and of its 3D view at chosen
times. It needs a Vulkan adapter: without a GPU, Mesa's software one
(lavapipe, Debian/Ubuntu package ``mesa-vulkan-drivers``; the GL fallback
cannot draw rerun's views). :func:`serve_web` serves a recording to a web
browser (``rerun --serve-web``).

The screenshots are what rerun draws, nothing redrawn: every pixel comes from
the viewer.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lusee_geom.errors import InputError

__all__ = [
    "SCREENSHOT_SIZE",
    "headless_viewer",
    "report_lines",
    "report_screenshots",
    "screenshot_playback",
    "serve_web",
    "stop_server",
    "web_url",
]

#: Size of the headless viewer's window [logical px] (``width``, ``height``).
SCREENSHOT_SIZE: tuple[int, int] = (1600, 900)
#: How long the viewer may take to start and to load a recording [s].
_START_TIMEOUT_S = 30.0
_LOAD_TIMEOUT_S = 120.0
_HINT = (
    "the headless rerun viewer needs a Vulkan adapter; without a GPU install Mesa's "
    "software one (apt-get install mesa-vulkan-drivers)"
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_exe() -> str:
    """The viewer binary itself (not a wrapper script that would outlive ``terminate``)."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    except ImportError:  # pragma: no cover - rerun-sdk ships rerun_cli
        pass
    exe = shutil.which("rerun")
    if exe is None:
        raise InputError(
            "the rerun viewer is not on PATH: expected the rerun-sdk package's `rerun`",
            source="rerun",
        )
    return exe


@contextlib.contextmanager
def headless_viewer(size: tuple[int, int] = SCREENSHOT_SIZE) -> Iterator[Any]:
    """A headless rerun viewer of our own, ended when the block ends.

    Parameters
    ----------
    size : (int, int) [px]
        Window width and height.

    Yields
    ------
    rerun.experimental.ViewerClient
        Connected to the viewer (on a free local port).

    Raises
    ------
    InputError
        No ``rerun`` on PATH, or the viewer exits or does not answer within
        30 s (with its last log lines and what to install).
    """
    from rerun.experimental import ViewerClient

    width, height = (int(v) for v in size)
    port = _free_port()
    env = dict(os.environ)
    env.setdefault("XDG_RUNTIME_DIR", tempfile.gettempdir())
    log = tempfile.TemporaryFile()  # the viewer's stderr (a pipe nobody reads could fill)
    proc = subprocess.Popen(
        [
            _rerun_exe(),
            "--headless",
            "--hide-welcome-screen",
            "--port",
            str(port),
            "--window-size",
            f"{width}x{height}",
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=log,
        env=env,
        start_new_session=True,  # its own process group: ended with everything it starts
    )

    def exited() -> InputError:
        log.seek(0)
        err = log.read().decode(errors="replace").splitlines()
        why = " | ".join(line.strip() for line in err if "panicked" in line)
        return InputError(
            f"the headless rerun viewer exited ({why or f'code {proc.returncode}'}): " + _HINT,
            source="rerun --headless",
        )

    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        client = None
        deadline = time.monotonic() + _START_TIMEOUT_S
        while True:
            if proc.poll() is not None:
                raise exited()
            try:
                client = client or ViewerClient.connect(url)
                client.get_state()
                break
            except ConnectionError:
                if time.monotonic() > deadline:
                    raise InputError(
                        f"the headless rerun viewer did not answer in {_START_TIMEOUT_S:g} s: "
                        + _HINT,
                        source="rerun --headless",
                    ) from None
                time.sleep(0.2)
        try:
            yield client
        except ConnectionError as exc:
            # it answered, then went away: most often it could not draw (no Vulkan adapter)
            for _ in range(50):
                if proc.poll() is not None:
                    raise exited() from exc
                time.sleep(0.1)
            raise InputError(
                f"the headless rerun viewer stopped answering ({exc})", source="rerun --headless"
            ) from exc
    finally:
        _end(proc)
        log.close()


def _end(proc: subprocess.Popen[bytes]) -> None:
    """End a viewer or server started here, and its process group."""
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:  # pragma: no cover - a stuck viewer
            continue


def _wait_loaded(client: Any, timeout_s: float = _LOAD_TIMEOUT_S) -> Any:
    """The viewer state once nothing is loading and every view has been laid out."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = client.get_state()
        ready = not state.loading and state.views and any(r.timelines for r in state.recordings)
        if ready:
            return state
        if time.monotonic() > deadline:
            raise InputError(
                f"the headless rerun viewer did not load the recording in {timeout_s:g} s",
                source="rerun --headless",
            )
        time.sleep(0.2)


def _side_by_side(client: Any, views: Sequence[Any]) -> bytes:
    """One PNG of the given views' screenshots, left to right."""
    import io

    from PIL import Image

    shots = [Image.open(io.BytesIO(client.take_screenshot(v.view_id))) for v in views]
    if len(shots) == 1:
        buf = io.BytesIO()
        shots[0].save(buf, format="PNG")
        return buf.getvalue()
    width = sum(s.width for s in shots)
    height = max(s.height for s in shots)
    canvas = Image.new("RGB", (width, height))
    x = 0
    for s in shots:
        canvas.paste(s.convert("RGB"), (x, 0))
        x += s.width
    buf = io.BytesIO()
    canvas.save(buf, format="PNG")
    return buf.getvalue()


def _renderer(client: Any) -> str:
    """The viewer's graphics adapter as its log names it, e.g. ``Vulkan llvmpipe (...)``."""
    import re

    for entry in client.get_logs():
        m = re.search(r"backend: (\w+).*?name: \"([^\"]+)\"", entry.message)
        if "wgpu adapter" in entry.message and m:
            return f"{m.group(1)} {m.group(2)}"
    return "an unknown adapter"


def _write_png(path: Path, png: bytes) -> Path:
    from lusee_geom.fileio import atomic_path

    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(png)
    return path


def screenshot_playback(
    rrd_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    times_utc: Sequence[Any] = (),
    size: tuple[int, int] = SCREENSHOT_SIZE,
    stem: str = "playback",
    settle_s: float = 1.0,
) -> dict[str, Any]:
    """Screenshots of a playback recording, drawn by a headless rerun viewer.

    Parameters
    ----------
    rrd_path : str or path-like
        A recording of :func:`lusee_viz.playback.record_playback`.
    out_dir : str or path-like
        Folder of the PNG files (made if missing).
    times_utc : sequence of str, numpy.datetime64 or datetime
        Times of the 3D-view screenshots (UTC, on the ``time`` timeline); the
        3D view is also shot as it opens.
    size : (int, int) [px]
        Viewer window width and height.
    stem : str
        File names: ``STEM.open.png`` (the whole viewer as it opens, paused on
        the first step),
        ``STEM.3d.png`` (its 3D views then, side by side), ``STEM.3d.<k>.png``
        (the 3D views at ``times_utc[k]``).
    settle_s : float [s]
        Wait after each time change before the screenshot (the software
        rasteriser draws a few frames).

    Returns
    -------
    dict
        ``open`` (Path), ``view_3d`` (Path), ``views_3d`` (list of Path, one a
        time), ``n_views_3d`` (3D views side by side in each), ``times_utc``
        (ISO strings), ``views`` (names of the viewer's views, in order),
        ``size`` (``(width, height)`` [px]), ``renderer`` (the viewer's graphics
        adapter, from its log).

    Raises
    ------
    InputError
        A missing recording; a viewer that cannot start or draw here (see
        :func:`headless_viewer`).
    """
    from lusee_geom.times import iso_utc_seconds, utc_scalar

    rrd = Path(rrd_path)
    if not rrd.is_file():
        raise InputError(f"{rrd} does not exist: expected a .rrd recording", source=str(rrd))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stamps = [utc_scalar(t, "times_utc") for t in times_utc]
    with headless_viewer(size) as client:
        client.open(str(rrd.resolve()))
        state = _wait_loaded(client)
        views_3d = [v for v in state.views if v.view_class == "3D"]
        if not views_3d:
            raise InputError("the recording's blueprint has no 3D view", source=str(rrd))
        # the viewer starts playing as it loads: go back to the first step, paused
        # (else the "open" shots depend on how fast this machine is)
        start = next(
            (tl.start for r in state.recordings for tl in r.timelines if tl.name == "time"), None
        )
        if start is None:
            client.set_time(play_state="paused")
        else:
            client.set_time("time", timestamp=np.datetime64(int(start), "ns"), play_state="paused")
        time.sleep(settle_s)
        opened = _write_png(out / f"{stem}.open.png", client.take_screenshot())
        first = _write_png(out / f"{stem}.3d.png", _side_by_side(client, views_3d))
        shots = []
        for k, t in enumerate(stamps):
            client.set_time("time", timestamp=np.datetime64(t, "ns"), play_state="paused")
            time.sleep(settle_s)
            shots.append(_write_png(out / f"{stem}.3d.{k}.png", _side_by_side(client, views_3d)))
        renderer = _renderer(client)
    return {
        "open": opened,
        "view_3d": first,
        "views_3d": shots,
        "times_utc": [iso_utc_seconds(t) for t in stamps],
        "n_views_3d": len(views_3d),
        "views": [v.name for v in state.views],
        "size": (int(size[0]), int(size[1])),
        "renderer": renderer,
    }


def web_url(web_port: int = 9090, grpc_port: int = 9876) -> str:
    """The address to open in a browser for :func:`serve_web` on these ports."""
    from urllib.parse import quote

    data = quote(f"rerun+http://localhost:{int(grpc_port)}/proxy", safe="")
    return f"http://localhost:{int(web_port)}?url={data}"


def stop_server(server: subprocess.Popen[bytes]) -> None:
    """End a :func:`serve_web` server (its whole process group)."""
    _end(server)


def report_screenshots(
    rrd_path: str | os.PathLike[str],
    figures_dir: str | os.PathLike[str],
    times_utc: Sequence[Any] = (),
) -> dict[str, Any]:
    """The study's playback figures: :func:`screenshot_playback`, or why there are none.

    Parameters
    ----------
    rrd_path : str or path-like
    figures_dir : str or path-like
        Folder of the PNG files (``playback.open.png``, ``playback.3d.png``,
        ``playback.3d.<k>.png``).
    times_utc : sequence
        Times of the 3D screenshots (e.g. ``write_playback(...)["screenshot_times"]``).

    Returns
    -------
    dict
        ``files`` (names relative to ``figures_dir``: the viewer on open, then
        the 3D views on open and at each time), ``times_utc``, ``renderer``;
        or ``skipped`` (the reason) when the headless viewer cannot start or
        draw here.
    """
    try:
        shots = screenshot_playback(rrd_path, figures_dir, times_utc=times_utc)
    except (InputError, ConnectionError, OSError) as exc:
        return {"skipped": str(exc)}
    files = [shots["open"], shots["view_3d"], *shots["views_3d"]]
    return {
        "files": [Path(f).name for f in files],
        "times_utc": shots["times_utc"],
        "renderer": shots["renderer"],
    }


def report_lines(shots: dict[str, Any] | None, figures: str = "figures") -> list[str]:
    """Markdown lines embedding :func:`report_screenshots`' figures (or saying why none).

    Parameters
    ----------
    shots : dict or None
        :func:`report_screenshots`' result; None gives no lines.
    figures : str
        The figures folder relative to the report.

    Returns
    -------
    list of str
    """
    if not shots:
        return []
    if "skipped" in shots:
        return ["", f"No screenshots of the playback: {shots['skipped']}."]
    files = shots["files"]
    lines = [
        "",
        f"Drawn by a headless rerun viewer (`rerun --headless`, {shots['renderer']}), "
        "as the recording opens and at telling moments of the first lunar day:",
        "",
        f"![the playback as it opens: the whole window in every plot]({figures}/{files[0]})",
        "",
        f"![its 3D views as it opens (East panel and top; West panel and top)]"
        f"({figures}/{files[1]})",
    ]
    for name, t in zip(files[2:], shots["times_utc"], strict=True):
        lines += ["", f"![the 3D views at {t}]({figures}/{name})"]
    return lines


def serve_web(
    rrd_path: str | os.PathLike[str], *, web_port: int = 9090, grpc_port: int = 9876
) -> subprocess.Popen[bytes]:
    """Serve a recording to web browsers: ``rerun --serve-web`` on it, in the background.

    Parameters
    ----------
    rrd_path : str or path-like
    web_port, grpc_port : int
        HTTP port of the web viewer, gRPC port of the data.

    Returns
    -------
    subprocess.Popen
        The server (in a process group of its own); open :func:`web_url` in a
        browser (the web viewer, told where the data are). End it with
        :func:`stop_server`.
    """
    rrd = Path(rrd_path)
    if not rrd.is_file():
        raise InputError(f"{rrd} does not exist: expected a .rrd recording", source=str(rrd))
    return subprocess.Popen(
        [
            _rerun_exe(),
            "--serve-web",
            "--web-viewer-port",
            str(int(web_port)),
            "--port",
            str(int(grpc_port)),
            str(rrd),
        ],
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
