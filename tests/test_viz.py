"""calibkit.viz: recorded meshcat scenes, offline HTML, geometry of the drawn robot."""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
import umsgpack

from calibkit import viz
from calibkit.core.errors import CalibkitError


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


class FakeArm:
    """Three revolute joints: a vertical axis at 0.4 m, a shoulder, an elbow 0.5 m out,
    and a tool 0.1 m past a 0.45 m forearm; frames composed by hand."""

    name = "fake3"
    joint_names = ["j1", "j2", "j3"]
    joint_types = ["revolute", "revolute", "revolute"]

    def joint_frames(self, q, params=None):
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.empty((len(q), 5, 4, 4))
        for k, (q1, q2, q3) in enumerate(q):
            T0 = np.eye(4)
            T1 = T0 @ _trans(z=0.4) @ _rz(q1)
            T2 = T1 @ _rx(np.pi / 2) @ _rz(q2)
            T3 = T2 @ _trans(x=0.5) @ _rz(q3)
            tool = T3 @ _trans(x=0.45) @ _trans(z=0.1)
            out[k] = [T0, T1, T2, T3, tool]
        return out


def _decoded(scene):
    return [umsgpack.unpackb(c) for c in scene.commands]


def _transform_at(scene, path):
    for cmd in _decoded(scene):
        if cmd["type"] == "set_transform" and cmd["path"] == path:
            return np.array(cmd["matrix"], dtype=float).reshape(4, 4).T
    raise KeyError(path)


def _object_at(scene, path):
    for cmd in _decoded(scene):
        if cmd["type"] == "set_object" and cmd["path"] == path:
            return cmd["object"]
    raise KeyError(path)


def test_robot_scene_draws_links_axes_and_triads():
    """Every link leg, joint axis, base and tool has an object under /meshcat/robot."""
    scene = viz.robot_scene(FakeArm(), [0.1, -0.3, 0.7])
    paths = set(scene.paths)
    for name in ("base", "base_frame", "tool_frame", "tool_offset", "link1_d", "link3_a",
                 "axis_j1", "axis_j2", "axis_j3"):
        assert f"/meshcat/robot/{name}" in paths, name
    assert "/meshcat/robot/link2_a" not in paths  # frames 1 and 2 coincide: nothing to draw


def test_link_cylinder_spans_the_link():
    """The cylinder of the 0.5 m upper arm is centred on it, along it, 0.5 m long."""
    arm = FakeArm()
    q = [0.4, -0.6, 0.2]
    scene = viz.robot_scene(arm, q)
    F = arm.joint_frames(q)[0]
    T = _transform_at(scene, "/meshcat/robot/link3_a")
    a, b = F[2, :3, 3], F[3, :3, 3]
    np.testing.assert_allclose(T[:3, 3], (a + b) / 2, atol=1e-12)
    np.testing.assert_allclose(T[:3, 1], (b - a) / np.linalg.norm(b - a), atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    geom = _object_at(scene, "/meshcat/robot/link3_a")["geometries"][0]
    assert geom["type"] == "CylinderGeometry"
    assert geom["height"] == pytest.approx(0.5)


def test_tool_triad_is_at_the_tool_frame():
    """The tool triad's transform is the model's tool frame."""
    arm = FakeArm()
    q = [1.0, 0.2, -0.4]
    scene = viz.robot_scene(arm, q)
    np.testing.assert_allclose(_transform_at(scene, "/meshcat/robot/tool_frame"),
                               arm.joint_frames(q)[0, -1], atol=1e-12)


def test_redraw_replaces_and_delete_removes():
    """Drawing under the same name replaces the old objects; delete removes them."""
    scene = viz.robot_scene(FakeArm(), [0, 0, 0])
    n = len(scene.commands)
    viz.add_robot(scene, FakeArm(), [0.5, 0.5, 0.5])
    assert len(scene.commands) == n
    viz.add_robot(scene, FakeArm(), [0.5, 0.5, 0.5], name="ghost", opacity=0.3)
    assert any(p.startswith("/meshcat/ghost/") for p in scene.paths)
    scene.delete("ghost")
    assert not any(p.startswith("/meshcat/ghost/") for p in scene.paths)
    assert any(p.startswith("/meshcat/robot/") for p in scene.paths)


def test_html_is_self_contained():
    """The page inlines meshcat's viewer and loads nothing from the network."""
    page = viz.robot_scene(FakeArm(), [0, 0, 0]).to_html()
    assert page.startswith("<!DOCTYPE html>")
    assert "new MeshCat.Viewer" in page
    assert "viewer.connect" not in page
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", page)
    assert len(page) > 500_000  # the bundle itself is inside


def test_html_commands_replay_the_recording():
    """The base64 blobs in the page are exactly the recorded msgpack commands."""
    scene = viz.robot_scene(FakeArm(), [0, 0, 0])
    page = scene.to_html()
    blobs = json.loads(re.search(r"var blobs = (\[.*?\]);", page, re.S).group(1))
    assert [base64.b64decode(b) for b in blobs] == scene.commands


def test_show_embeds_the_page_in_an_iframe_srcdoc():
    """show() needs no server: the whole page sits in the iframe's srcdoc."""
    scene = viz.robot_scene(FakeArm(), [0, 0, 0], height=300)
    out = scene.show()
    frag = out.data
    assert "height: 300px" in frag
    srcdoc = re.search(r'srcdoc="([^"]*)"', frag, re.S).group(1)
    assert html.unescape(srcdoc) == scene.to_html()
    assert scene._repr_html_() == frag


def test_static_html_works_without_server():
    """meshcat's own Visualizer.static_html() works on the recorder (no zmq server)."""
    scene = viz.robot_scene(FakeArm(), [0, 0, 0])
    assert "new MeshCat.Viewer" in scene.vis.static_html()


def test_save_html_and_png(tmp_path):
    """save_html writes the page, save_png a PNG snapshot for the report."""
    scene = viz.robot_scene(FakeArm(), [0.2, 0.1, 0.3])
    viz.add_points(scene, "targets", np.array([[0.5, 0.0, 0.5], [0.6, 0.1, 0.4]]), "red")
    p = scene.save_html(tmp_path / "sub" / "view.html")
    assert p.read_text(encoding="utf-8") == scene.to_html()
    png = scene.save_png(tmp_path / "view.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_error_vectors_are_magnified_and_coloured_by_size():
    """Vector tips sit at p_from + magnify * error; the largest error is the reddest."""
    p_from = np.array([[0.5, 0.0, 0.5], [0.5, 0.2, 0.5], [0.5, 0.4, 0.5]])
    err = np.array([[1e-4, 0, 0], [0, 5e-4, 0], [0, 0, 1e-3]])
    scene = viz.Scene()
    viz.add_error_vectors(scene, "errors", p_from, p_from + err, magnify=100)
    geom = _object_at(scene, "/meshcat/errors/vectors")["geometries"][0]
    attrs = geom["data"]["attributes"]
    pos = np.frombuffer(attrs["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
    col = np.frombuffer(attrs["color"]["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pos[0::2], p_from, atol=1e-6)
    np.testing.assert_allclose(pos[1::2], p_from + 100 * err, atol=1e-6)
    red_minus_green = col[1::2, 0] - col[1::2, 1]
    assert np.all(np.diff(red_minus_green) > 0)
    assert "x100" in scene.legend[0] and "1 mm" in scene.legend[0]
    assert "calibkit-legend" in scene.to_html()


def test_error_colors_scale():
    """0 is green, vmax and beyond are red, half way is yellow."""
    c = viz.error_colors([0.0, 0.5e-3, 1e-3, 2e-3], vmax=1e-3)
    assert c[0, 1] > c[0, 0]            # green
    assert c[1, 0] > 0.9 and c[1, 1] > 0.7  # yellow
    np.testing.assert_allclose(c[2], c[3])  # clipped at red
    assert c[2, 0] > 0.8 and c[2, 1] < 0.2


def test_points_accept_per_point_colours():
    """(N, 3) colours are passed through per vertex."""
    pts = np.array([[0, 0, 0], [1, 0, 0]], dtype=float)
    scene = viz.add_points(viz.Scene(), "p", pts, color=np.array([[1, 0, 0], [0, 0, 1]]))
    attrs = _object_at(scene, "/meshcat/p")["geometries"][0]["data"]["attributes"]
    col = np.frombuffer(attrs["color"]["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(col, [[1, 0, 0], [0, 0, 1]])


def test_add_frame_places_a_triad():
    """add_frame records the transform it was given."""
    T = _trans(0.1, 0.2, 0.3) @ _rz(0.5)
    scene = viz.add_frame(viz.Scene(), "frames/tracker2base", T, scale=0.2)
    np.testing.assert_allclose(_transform_at(scene, "/meshcat/frames/tracker2base"), T)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((3, 2)), "shape"),
    (np.array([[0.0, 0.0, np.nan]]), "NaN"),
])
def test_bad_points_raise_calibkit_error(bad, message):
    """Malformed points give a CalibkitError that says what is wrong."""
    with pytest.raises(CalibkitError, match=message):
        viz.add_points(viz.Scene(), "p", bad)


def test_bad_inputs_raise_calibkit_error():
    """Wrong shapes for vectors, frames, configurations and colours are reported."""
    with pytest.raises(CalibkitError, match="p_to"):
        viz.add_error_vectors(viz.Scene(), "e", np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(CalibkitError, match="4x4"):
        viz.add_frame(viz.Scene(), "f", np.eye(3))
    with pytest.raises(CalibkitError, match="one configuration"):
        viz.robot_scene(FakeArm(), np.zeros((2, 3)))
    with pytest.raises(CalibkitError, match="colour"):
        viz.add_points(viz.Scene(), "p", np.zeros((1, 3)), color="chartreuse-ish")


def test_live_visualizer_receives_every_command():
    """With vis=..., each command also goes to the live window."""
    class Window:
        def __init__(self):
            self.sent = []

        def send(self, command):
            self.sent.append(command.lower()["type"])

    class Vis:
        window = Window()

    vis = Vis()
    scene = viz.robot_scene(FakeArm(), [0, 0, 0], vis=vis)
    assert len(vis.window.sent) >= len(scene.commands)
    assert "set_object" in vis.window.sent


def test_robot_scene_of_the_builtin_ur10e():
    """The real kinematic model draws, and its tool triad is the model's fk."""
    from calibkit import load_model

    model = load_model("ur10e")
    q = np.array([0.1, -1.2, 1.4, -1.7, -1.5, 0.3])
    scene = viz.robot_scene(model, q)
    np.testing.assert_allclose(_transform_at(scene, "/meshcat/robot/tool_frame"),
                               model.fk(q[None])[0], atol=1e-12)
    n_axes = sum(p.startswith("/meshcat/robot/axis_") for p in scene.paths)
    assert n_axes == model.n_joints
    assert "<title>ur10e</title>" in scene.to_html()


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")),
                    reason="headless Chromium not installed (optional: apt-get install chromium)")
def test_html_renders_in_headless_chromium(tmp_path):
    """Opened from a file with no network, the page builds a WebGL canvas without errors."""
    scene = viz.robot_scene(FakeArm(), [0.2, -0.4, 0.8])
    viz.add_error_vectors(scene, "errors", np.array([[0.5, 0, 0.5]]),
                          np.array([[0.5, 0, 0.5005]]))
    page = scene.save_html(tmp_path / "view.html")
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    proc = subprocess.run(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'profile'}", "--enable-unsafe-swiftshader",
         "--virtual-time-budget=4000", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=120)
    assert "<canvas" in proc.stdout, proc.stderr[-2000:]


def test_push_replays_the_scene_into_a_live_visualizer():
    """push(vis) sends every recorded command over the visualizer's zmq socket."""
    class Socket:
        def __init__(self):
            self.frames = []

        def send_multipart(self, frames):
            self.frames.append(frames)

        def recv(self):
            return b"ok"

    class Window:
        zmq_socket = Socket()

    class Vis:
        window = Window()

    scene = viz.robot_scene(FakeArm(), [0, 0, 0])
    vis = Vis()
    scene.push(vis)
    assert [f[2] for f in vis.window.zmq_socket.frames] == scene.commands
    for frames in vis.window.zmq_socket.frames:
        assert umsgpack.unpackb(frames[2])["type"] == frames[0].decode()


def test_add_lines_records_segments_and_rejects_mismatch():
    """add_lines draws M segments into the static HTML; mismatched ends are a clear error."""
    import numpy as np
    import pytest

    from calibkit import viz
    from calibkit.core.errors import CalibkitError

    scene = viz.Scene("lines")
    a = np.zeros((3, 3))
    b = np.eye(3)
    viz.add_lines(scene, "edges", a, b, colors=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert "1 objects" in repr(scene) and len(scene.to_html()) > 1000
    assert np.allclose(scene._points().max(axis=0), 1.0)
    with pytest.raises(CalibkitError, match="3 start points for 2 end points"):
        viz.add_lines(scene, "bad", a, b[:2])
