"""The virtual operator of step 07_handeye: takes the hand-eye images on the virtual cell.

What the engineer does on a real cell: mounts the camera and the board (recorded in
``cell.yaml`` ``handeye``), jogs the robot to views that tilt the camera about several axes,
takes one image per view and exports the images and the robot's joint readings. Here the
views are planned for rotation diversity with the model the cell has (calibrated if 04 ran),
the virtual camera renders each image from the *true* robot pose, and the files are stored
exactly as a real session exports them: ``raw/07_handeye/images/img_NNN.png`` (or ``.jpg``) and
``raw/07_handeye/poses/poses.csv`` (``pose, image, <joints>`` rad). The truth stays in the
simulator.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calibkit.inputs import store_input

STEP = "07_handeye"

__all__ = ["produce", "write_sample", "capture", "SAMPLE_README"]


def _encode(img, fmt: str) -> bytes:
    ext = ".jpg" if fmt in ("jpg", "jpeg") else ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, 92] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 images
        raise RuntimeError("image encoding failed")
    return buf.tobytes()


def capture(cell, smoke: bool = False, n_views: int | None = None, image_size=None,
            setup: str | None = None, views: str | None = None, seed: int = 7):
    """Plan the views, drive the virtual robot and take the images.

    Returns
    -------
    session : calibkit.sim.camera.CapturedSession
    rig : calibkit.sim.camera.HandEyeRig
        With the truth (tests and benchmarks only).
    truth : dict
    """
    from calibkit.workflow import scenarios
    from calibkit.workflow.virtual.collect import open_plain as virtual_cell
    from calibkit.steps.handeye.config import board_for_cell, set_handeye, setup_for_cell
    from calibkit.steps.handeye.planning import plan_views
    from calibkit.sim.camera import capture_session, default_intrinsics, make_rig
    from calibkit.steps.tcp_frames import model_for_cell

    setup = setup_for_cell(cell, setup)
    n_views = n_views or (8 if smoke else 15)
    image_size = tuple(image_size or ((640, 480) if smoke else (1280, 960)))
    views = views or scenarios.notebook_parameters(cell, STEP).get("views", "planned")
    vcell = virtual_cell(cell)       # the robot as mastering left it
    vcell.warm_up()                  # measure warm, as the identification did
    rig = make_rig(vcell, setup, board=board_for_cell(cell, required=False),
                   intrinsics=default_intrinsics(*image_size))
    set_handeye(cell, rig.board, setup)  # the engineer writes down the board used
    model = model_for_cell(cell).model
    plan = plan_views(model, n_views, rig.X_nominal, rig.target_nominal, rig.board,
                      rig.intrinsics_nominal, setup, rng=np.random.default_rng(seed))
    half_out = plan_views(model, 1, rig.X_nominal, rig.target_nominal, rig.board,
                          rig.intrinsics_nominal, setup, rng=np.random.default_rng(seed + 1),
                          margin=-0.15, aim_jitter=1.2, q_seed=plan["q"][0])
    q = np.vstack([plan["q"], half_out["q"]])
    if views == "single_axis":  # what a hurried engineer does: only turn the last joint
        q = scenarios.single_axis_views(model, plan["q"][0], n_views)
    session, truth = capture_session(vcell, rig, q, progress=not smoke)
    return session, rig, truth


def produce(cell, smoke: bool = False, image_format: str = "png", **options) -> list[str]:
    """Take a hand-eye session on the virtual cell and store its files in ``raw/07_handeye/``.

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell.
    smoke : bool
        Small, fast sizes (8 views at 640×480 instead of 15 at 1280×960).
    image_format : {"png", "jpg"}
    **options
        ``n_views``, ``image_size`` (w, h), ``setup``, ``views`` ("planned" / "single_axis").

    Returns
    -------
    list of str
        The raw names stored (images first, then the pose file).
    """
    session, _, _ = capture(cell, smoke=smoke, **options)
    ext = "jpg" if image_format in ("jpg", "jpeg") else "png"
    names = [f"img_{i:03d}.{ext}" for i in range(session.n_poses)]
    stored = [store_input(cell, STEP, "images", _encode(img, ext), name, source=session.source)
              for img, name in zip(session.images, names)]
    stored.append(store_input(cell, STEP, "poses", session.poses_csv(names).encode("utf-8"),
                              "poses.csv", source=session.source))
    return stored


SAMPLE_README = """# 07_handeye sample session

A hand-eye session recorded on the virtual UR10e cell (seed {seed}), exactly as a real
eye-in-hand session exports it: {n} camera images (`img_NNN.jpg`, {w}×{h} px, JPEG) and the
robot log `poses.csv` (`pose, image, <UR joint names>`, rad; one row per image, paired by
file name). The last view has the board partly out of the image on purpose.

The board (enter it in `cell.yaml` before importing):

```yaml
handeye:
  setup: eye_in_hand
  board: {{squares_x: {sx}, squares_y: {sy}, square_mm: {sq:g}, marker_mm: {mk:g}, dictionary: {dic}}}
```

Import into a real-type cell and run the step:

```bash
calibkit new CELL --robot ur10e
calibkit import CELL handeye sample_data/07_handeye/poses.csv sample_data/07_handeye/img_*.jpg
calibkit run CELL --step handeye
```

Regenerate (bit-identical): `python -c "from calibkit.workflow.virtual.handeye import
write_sample; write_sample('sample_data/07_handeye')"`. The truth (cam2flange) is not in
these files; the tests recompute it from the seed.
"""


def write_sample(out_dir, seed: int = 7, n_views: int = 11, image_size=(640, 480)) -> list:
    """Record the sample session of a virtual ur10e cell into ``out_dir`` (JPEG images,
    ``poses.csv`` and a README); returns the paths written."""
    import shutil
    import tempfile

    from calibkit.cell import Cell

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cell = Cell.create(Path(tmp) / "cell", robot="ur10e", virtual_seed=seed)
        names = produce(cell, smoke=True, image_format="jpg", n_views=n_views,
                        image_size=image_size)
        paths = []
        for n in names:
            dst = out / Path(n).name
            shutil.copyfile(cell.path / "raw" / n, dst)
            paths.append(dst)
        from calibkit.steps.handeye.config import board_for_cell

        b = board_for_cell(cell)
    readme = out / "README.md"
    readme.write_text(SAMPLE_README.format(seed=seed, n=len(names) - 1, w=image_size[0],
                                           h=image_size[1], sx=b.squares_x, sy=b.squares_y,
                                           sq=b.square_length * 1e3, mk=b.marker_length * 1e3,
                                           dic=b.dictionary), encoding="utf-8")
    return paths + [readme]
