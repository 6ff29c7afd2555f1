"""Screenshots of a recording in the real Rerun viewer, without a display (tests, docs, README).

The viewer of ``rerun-sdk`` runs headless on Mesa's software Vulkan
driver (lavapipe; Debian/Ubuntu package ``mesa-vulkan-drivers``) and is
driven over gRPC with :class:`rerun.experimental.ViewerClient`: open a
file, set the time cursor, take a screenshot of the whole viewer or of
one view. The OpenGL backend does not work without a display.

>>> reason = viewer_unavailable()
>>> reason is None or isinstance(reason, str)
True

Command line (the README's picture)::

    python -m crowdfv.screenshot FILE.rrd OUT.png --time 4 --width 1600 --height 1000 --scale 0.75
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["LAVAPIPE_ICD", "viewer_unavailable", "headless_viewer", "Viewer"]

#: Mesa's software Vulkan driver (lavapipe) on x86_64 Debian/Ubuntu
LAVAPIPE_ICD = "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json"


def _rerun_executable():
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return str(exe)
    return shutil.which("rerun")


def viewer_unavailable(icd=LAVAPIPE_ICD):
    """``None`` when a headless viewer can run here, else the reason (a sentence)."""
    try:
        import rerun.experimental  # noqa: F401
    except ImportError as err:
        return f"rerun-sdk is not installed ({err})"
    if _rerun_executable() is None:
        return "the rerun viewer (the `rerun` command of rerun-sdk) is not on PATH"
    if not Path(icd).is_file():
        return (f"no Vulkan software driver at {icd} (install Mesa's lavapipe: apt-get install mesa-vulkan-drivers); "
                "the headless viewer needs Vulkan")
    return None


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Viewer:
    """A headless viewer process and its :class:`rerun.experimental.ViewerClient` (see :func:`headless_viewer`)."""

    def __init__(self, process, client):
        self.process = process
        self.client = client
        self.recording = None

    def open(self, rrd, *, timeout=60.0):
        """Open ``rrd`` and wait until its timelines have arrived; returns the viewer's state."""
        self.client.open(str(rrd))
        t0 = time.monotonic()
        while True:
            state = self.client.get_state()
            recs = [r for r in state.recordings if r.timelines]
            if recs and not state.loading:
                self.recording = recs[-1]
                return state
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"{rrd}: the viewer did not load it within {timeout:g} s")
            time.sleep(0.25)

    def views(self):
        """``{name: view_id}`` of the views of the open recording's blueprint."""
        return {v.name: v.view_id for v in self.client.get_state().views}

    def screenshot(self, *, t=None, timeline="time", view=None, settle=1.0, tries=20):
        """PNG bytes of the viewer (or of the view with id ``view``) at time ``t`` (seconds), once drawn.

        The viewer draws asynchronously: screenshots are taken ``settle``
        seconds apart until two in a row are identical (at most ``tries``).
        """
        if t is not None:
            self.client.set_time(timeline, duration=float(t), play_state="paused")
        prev = None
        for _ in range(tries):
            time.sleep(settle)
            png = self.client.take_screenshot(view)
            if png == prev:
                return png
            prev = png
        return prev


@contextlib.contextmanager
def headless_viewer(*, width=1600, height=1000, icd=LAVAPIPE_ICD, timeout=60.0, log=None):
    """Start ``rerun --headless --renderer vulkan`` on a free port; yields a :class:`Viewer`.

    The process (and its children) are stopped on exit. ``log``: a path for
    the viewer's output (default: discarded).
    """
    reason = viewer_unavailable(icd)
    if reason is not None:
        raise RuntimeError(reason)
    from rerun.experimental import ViewerClient

    port = _free_port()
    env = dict(os.environ, VK_ICD_FILENAMES=str(icd))
    out = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115 (closed below)
    proc = subprocess.Popen([_rerun_executable(), "--headless", "--renderer", "vulkan", "--window-size",
                             f"{int(width)}x{int(height)}", "--port", str(port)], env=env, stdout=out,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        t0 = time.monotonic()
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the headless viewer exited with code {proc.returncode}"
                                   + (f" (see {log})" if log else ""))
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
                break
            except (ConnectionError, OSError, RuntimeError):
                if time.monotonic() - t0 > timeout:
                    raise TimeoutError(f"the headless viewer did not answer on port {port} within {timeout:g} s") \
                        from None
                time.sleep(0.25)
        yield Viewer(proc, client)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if out is not subprocess.DEVNULL:
            out.close()


def main(argv=None):
    """``python -m crowdfv.screenshot FILE.rrd OUT.png [--time T] [--scale S]``."""
    ap = argparse.ArgumentParser(prog="python -m crowdfv.screenshot",
                                 description="Screenshot of a recording in the headless Rerun viewer.")
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--time", type=float, default=None, help="time cursor (s of the 'time' timeline)")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--scale", type=float, default=1.0, help="downscale the PNG by this factor (e.g. 0.6)")
    ap.add_argument("--view", default=None, help="only this view (its name in the blueprint)")
    ap.add_argument("--wait", type=float, default=6.0,
                    help="seconds to wait after loading, so the viewer's start-up notices fade (default 6)")
    args = ap.parse_args(argv)
    reason = viewer_unavailable()
    if reason is not None:
        print(f"error: {reason}", file=sys.stderr)
        return 2
    if not args.rrd.is_file():
        print(f"error: {args.rrd}: no such file", file=sys.stderr)
        return 2
    with headless_viewer(width=args.width, height=args.height) as v:
        v.open(args.rrd)
        view = None
        if args.view is not None:
            views = v.views()
            if args.view not in views:
                print(f"error: --view {args.view!r}: not a view of {args.rrd} ({', '.join(sorted(views))})",
                      file=sys.stderr)
                return 2
            view = views[args.view]
        time.sleep(max(0.0, args.wait))
        png = v.screenshot(t=args.time, view=view)
    if args.scale != 1.0:
        import io

        from PIL import Image

        im = Image.open(io.BytesIO(png)).convert("RGB")
        im = im.resize((round(im.width * args.scale), round(im.height * args.scale)), Image.LANCZOS)
        buf = io.BytesIO()
        im.save(buf, format="PNG", optimize=True)
        png = buf.getvalue()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    args.png.write_bytes(png)
    print(f"{args.png}: {len(png) / 1024:.0f} KiB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
