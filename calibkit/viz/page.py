"""The offline page of a scene: meshcat imported lazily, the recorder that stands in for
meshcat's window (:class:`_RecordingWindow`, the server's last-write-wins tree) and the
self-contained HTML document (meshcat's bundled ``main.min.js`` inlined, the commands embedded
as msgpack)."""

from __future__ import annotations

import base64
import html as _html
import json
import os
import warnings
from typing import Sequence

from calibkit.core.errors import CalibkitError


def _meshcat():
    """Import meshcat lazily (it pulls in zmq/tornado) with a helpful error."""
    try:
        with warnings.catch_warnings():
            # meshcat imports pyzmq's deprecated eventloop module at import time.
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.commands
            import meshcat.geometry
    except ImportError as exc:  # pragma: no cover - environment problem
        raise CalibkitError(
            f"meshcat is not importable ({exc}).",
            where="calibkit.viz",
            fix="install the project environment: `make test` or "
            "`.venv/bin/pip install -r environment.txt`.",
        ) from exc
    return meshcat


class _RecordingWindow:
    """Stands in for ``meshcat.visualizer.ViewerWindow``: records instead of sending.

    Keeps the server's semantics: the last ``set_object`` at a path replaces the
    earlier one (and its properties), the last ``set_transform`` wins, ``delete``
    removes everything recorded under a path. ``live``, if given, is a real window
    that receives every command as well.
    """

    def __init__(self, live=None):
        self.live = live
        self.entries: list[tuple[str, str, bytes]] = []  # (type, path, msgpack bytes)

    # meshcat.Visualizer calls window.send(command) for every drawing call.
    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        ctype = data["type"]
        path = data.get("path", "")
        packed = umsgpack.packb(data)
        if ctype == "set_object":
            self.entries = [e for e in self.entries
                            if not (e[1] == path and e[0] in ("set_object", "set_property"))]
        elif ctype == "set_transform":
            self.entries = [e for e in self.entries
                            if not (e[1] == path and e[0] == "set_transform")]
        elif ctype == "delete":
            prefix = path.rstrip("/") + "/"
            self.entries = [e for e in self.entries
                            if not (e[1] == path or e[1].startswith(prefix))]
        self.entries.append((ctype, path, packed))
        if self.live is not None:
            self.live.send(command)

    def get_scene(self) -> str:
        """What ``Visualizer.static_html()`` returns: the self-contained page."""
        return _page_html([e[2] for e in self.entries])

    def close(self) -> None:  # Visualizer.close() compatibility
        pass


_MAIN_JS_CACHE: dict[str, str] = {}


def _main_min_js() -> str:
    """The meshcat viewer bundle shipped inside the meshcat package (no network)."""
    meshcat = _meshcat()
    path = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")
    if path not in _MAIN_JS_CACHE:
        try:
            with open(path, encoding="utf-8") as f:
                src = f.read()
        except OSError as exc:  # pragma: no cover - broken install
            raise CalibkitError(
                "meshcat's viewer bundle is missing.", where=path,
                fix="reinstall meshcat: `.venv/bin/pip install --force-reinstall meshcat`.",
            ) from exc
        # The bundle is inlined in a <script>; never let it close the tag early.
        _MAIN_JS_CACHE[path] = src.replace("</script", "<\\/script")
    return _MAIN_JS_CACHE[path]


def _page_html(commands: Sequence[bytes], title: str = "calibkit", legend: Sequence[str] = (),
               close_controls: bool = True, target: Sequence[float] | None = None) -> str:
    """A complete, self-contained HTML document replaying ``commands``."""
    blobs = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    legend_html = ""
    if legend:
        legend_html = ('<div id="calibkit-legend">'
                       + "<br>".join(_html.escape(line) for line in legend) + "</div>")
    close_js = "try { viewer.gui.close(); } catch (e) {}" if close_controls else ""
    target_js = ""
    if target is not None:
        # Orbit target, in the camera's parent frame (three.js y-up): world (x, y, z) -> (x, z, -y).
        x, y, z = (float(v) for v in target)
        target_js = (f"try {{ viewer.controls.target.set({x!r}, {z!r}, {-y!r}); "
                     "viewer.controls.update(); viewer.set_dirty(); } catch (e) {}")
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{_html.escape(title)}</title>
<style>
  body {{ margin: 0; overflow: hidden; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #calibkit-legend {{ position: absolute; left: 8px; bottom: 8px; padding: 4px 7px;
    font: 12px/1.35 sans-serif; color: #222; background: rgba(255,255,255,0.85);
    border-radius: 3px; pointer-events: none; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{legend_html}
<script>
{_main_min_js()}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var blobs = {blobs};
  for (var k = 0; k < blobs.length; k++) {{
    var s = atob(blobs[k]), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    viewer.handle_command_bytearray(a);
  }}
}})();
{close_js}
{target_js}
</script>
</body>
</html>
"""
