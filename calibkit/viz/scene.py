""":class:`Scene`: a meshcat scene recorded in memory; HTML page, notebook view, live mirror."""

from __future__ import annotations

import html as _html
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from calibkit.viz.page import _meshcat, _page_html, _RecordingWindow
from calibkit.viz.snapshot import _Snapshot


class Scene(_Snapshot):
    """A meshcat scene recorded in memory; renders offline.

    Parameters
    ----------
    title : str
        Page title of the HTML export.
    vis : meshcat.Visualizer, optional
        A live visualizer (with its server) that also receives every command.
    height : int
        Height in pixels of the notebook view.

    Examples
    --------
    >>> scene = Scene("demo")
    >>> add_frame(scene, "world", np.eye(4))          # doctest: +SKIP
    >>> scene.save_html("view.html")                  # doctest: +SKIP
    >>> scene.show()                                  # doctest: +SKIP
    """

    def __init__(self, title: str = "calibkit", vis=None, height: int = 480):
        meshcat = _meshcat()
        self.title = title
        self.height = int(height)
        self.legend: list[str] = []
        self.camera_target: np.ndarray | None = None
        self._window = _RecordingWindow(live=None if vis is None else vis.window)
        self.vis = meshcat.Visualizer(window=self._window)
        # Simple geometric copy of what was drawn, for the matplotlib snapshot.
        self._prims: dict[str, list[tuple[tuple, np.ndarray]]] = {}

    # -- meshcat API passthrough
    def __getitem__(self, path: str):
        """``scene["robot/link1"]`` is a meshcat Visualizer view at that path."""
        return self.vis[path]

    def delete(self, name: str | None = None) -> None:
        """Remove ``name`` (or everything drawn) from the scene."""
        if name is None:
            self.vis.delete()
            self._prims.clear()
        else:
            self.vis[name].delete()
            for key in [k for k in self._prims if k == name or k.startswith(name + "/")]:
                del self._prims[key]

    def set_camera(self, position: Sequence[float], target: Sequence[float] | None = None) -> None:
        """Place the default camera at ``position`` looking at ``target`` (m, scene frame, z up).

        ``target`` (the orbit centre; default the origin) applies to the HTML export
        only: a live meshcat server always orbits about the origin.
        """
        if target is not None:
            self.camera_target = np.asarray(target, dtype=float).reshape(3)
        x, y, z = (float(v) for v in position)
        # meshcat's camera lives in a frame rotated by Rx(+90 deg) (three.js is y-up).
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def set_property(self, path: str, key: str, value) -> None:
        self.vis[path].set_property(key, value)

    @property
    def commands(self) -> list[bytes]:
        """The recorded meshcat commands, msgpack-encoded, in replay order."""
        return [e[2] for e in self._window.entries]

    @property
    def paths(self) -> list[str]:
        """Paths (``/meshcat/...``) that currently hold an object."""
        return [e[1] for e in self._window.entries if e[0] == "set_object"]

    def push(self, vis) -> None:
        """Replay the whole recorded scene into a live ``meshcat.Visualizer``."""
        for ctype, path, packed in self._window.entries:
            vis.window.zmq_socket.send_multipart(
                [ctype.encode("utf-8"), path.encode("utf-8"), packed])
            vis.window.zmq_socket.recv()

    # -- output
    def to_html(self) -> str:
        """A self-contained HTML page of the scene (inline JS, no network)."""
        return _page_html(self.commands, title=self.title, legend=self.legend,
                          target=self.camera_target)

    def save_html(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_html` to ``path`` and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_html(), encoding="utf-8")
        os.replace(tmp, path)
        return path

    def iframe_html(self, height: int | None = None) -> str:
        """An ``<iframe srcdoc=...>`` fragment embedding the page (notebook output)."""
        h = self.height if height is None else int(height)
        srcdoc = self.to_html().replace("&", "&amp;").replace('"', "&quot;")
        return (f'<div style="height: {h}px; width: 100%; overflow: hidden; resize: both">'
                f'<iframe srcdoc="{srcdoc}" style="width: 100%; height: 100%; border: none" '
                f'title="{_html.escape(self.title)}"></iframe></div>')

    def show(self, height: int | None = None):
        """Display in a notebook (works with no server and in exported HTML)."""
        from IPython.display import HTML

        return HTML(self.iframe_html(height))

    def _repr_html_(self) -> str:
        return self.iframe_html()

    def __repr__(self) -> str:
        return f"<calibkit.viz.Scene {self.title!r}: {len(self.paths)} objects>"
    # -- internal: bookkeeping for the snapshot
    def _record(self, name: str, prim: tuple, points: np.ndarray) -> None:
        self._prims.setdefault(name, []).append(
            (prim, np.asarray(points, dtype=float).reshape(-1, 3)))

    def _points(self) -> np.ndarray:
        """All points drawn so far, (M, 3) m (for framing the camera / the snapshot)."""
        chunks = [pts for prims in self._prims.values() for _, pts in prims]
        return np.vstack(chunks) if chunks else np.zeros((0, 3))

    def _clear(self, name: str) -> None:
        self._prims.pop(name, None)
