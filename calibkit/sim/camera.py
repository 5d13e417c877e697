"""A virtual camera that renders real images of a ChArUco board (for the hand-eye step).

It implements :class:`calibkit.sim.sensors.Camera`: :meth:`VirtualCamera.capture` returns a
uint8 image, as a camera SDK would, and calibkit detects the board in it with OpenCV exactly as
in an image from a real camera (:func:`calibkit.core.vision.detect_board`). Nothing about the pose
leaves the camera except the pixels; the truth (``last_target2cam``) is for tests only.

How an image is made
--------------------
For every pixel (``supersample`` x ``supersample`` samples per pixel) the ray through the
*distorted* pixel is found once per camera by inverting OpenCV's distortion model
(``cv2.undistortPointsIter``), so the lens distortion is exactly OpenCV's. Per image, each ray is
intersected with the board plane through the true homography ``[r1 r2 t]⁻¹`` and the printed
board (a texture at 0.1 mm per texel, with a mip-map pyramid chosen by the footprint of a
sample) is looked up with ``cv2.remap``. Then optics and sensor: Gaussian blur (defocus / lens
PSF), vignetting, exposure, photon shot noise, read noise, black level, 8-bit quantisation and
saturation. The back of the board and everything off the sheet show the background.

The truth comes from the virtual cell's true robot (pinocchio), never from calibkit's model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.vision import CameraIntrinsics, CharucoBoardSpec, project_points

__all__ = ["RenderConfig", "VirtualCamera", "HandEyeRig", "make_rig", "default_intrinsics",
           "capture_session", "CapturedSession"]


@dataclass(frozen=True)
class RenderConfig:
    """Optics and sensor of the virtual camera.

    Attributes
    ----------
    supersample : int
        Samples per pixel along each axis (anti-aliasing), 2 is enough for corner accuracy.
    blur_sigma_px : float
        σ of the Gaussian point-spread function (defocus, lens), output px.
    exposure : float
        Relative exposure: 1.0 puts white paper at about 80 % of full scale; > 1.25 saturates it.
    full_well_e : float
        Electrons at full scale (255 DN); sets the photon shot noise.
    read_noise_e : float
        Read noise, electrons (σ).
    black_level_dn : float
        Offset added by the sensor, DN.
    vignetting : float
        Relative illumination drop at the image corners (cos⁴-like falloff, 0 = none).
    paper, ink, background : float
        Reflectances of the white paper, the black print and the scene around the board.
    texture_px_per_m : float
        Resolution of the board texture (10 000: 0.1 mm per texel).
    sheet_margin : float
        White paper around the squares, m.
    """

    supersample: int = 2
    blur_sigma_px: float = 0.6
    exposure: float = 1.0
    full_well_e: float = 6000.0
    read_noise_e: float = 12.0
    black_level_dn: float = 4.0
    vignetting: float = 0.25
    paper: float = 0.85
    ink: float = 0.05
    background: float = 0.3
    texture_px_per_m: float = 10_000.0
    sheet_margin: float = 0.01

    def with_(self, **changes) -> "RenderConfig":
        return replace(self, **changes)


def default_intrinsics(width: int = 1280, height: int = 960) -> CameraIntrinsics:
    """A typical machine-vision camera with a 60° lens and mild barrel distortion."""
    return CameraIntrinsics.from_fov(width, height, 60.0,
                                     dist_coeffs=(-0.11, 0.09, 4e-4, -3e-4, 0.0),
                                     principal_offset=(0.012 * width, -0.008 * height))


class VirtualCamera:
    """A camera of the virtual cell (implements :class:`calibkit.sim.sensors.Camera`).

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        The *true* intrinsics (the calibration estimates them from the images).
    board : CharucoBoardSpec
        The board in the scene.
    scene : callable () -> (4, 4) array
        Returns the current true ``target2cam`` (board pose in the camera frame, m).
    rng : numpy.random.Generator
        Sensor noise.
    render : RenderConfig, optional

    Attributes
    ----------
    width, height : int
    last_target2cam : (4, 4) array or None
        Truth of the last :meth:`capture` (tests and benchmarks only).
    """

    def __init__(self, intrinsics: CameraIntrinsics, board: CharucoBoardSpec,
                 scene: Callable[[], np.ndarray], rng: np.random.Generator,
                 render: RenderConfig | None = None):
        self.intrinsics = intrinsics
        self.board = board
        self.scene = scene
        self.rng = rng
        self.render_config = render if render is not None else RenderConfig()
        self.width, self.height = intrinsics.width, intrinsics.height
        self.last_target2cam = None
        self._rays = None
        self._mips = None
        self._shading = None

    # ------------------------------------------------------------------ caches
    def _ray_grid(self) -> np.ndarray:
        """(3, H*s*W*s) float32 normalised rays (x, y, 1) of every sample, distortion inverted."""
        if self._rays is None:
            k = self.intrinsics
            self._rays = _ray_grid(k.width, k.height, int(self.render_config.supersample),
                                   tuple(k.camera_matrix.ravel()), tuple(k.dist_coeffs))
        return self._rays

    def _texture_pyramid(self) -> list[np.ndarray]:
        if self._mips is None:
            rc = self.render_config
            tex = self.board.image(rc.texture_px_per_m, rc.sheet_margin).astype(np.float32) / 255.0
            refl = rc.ink + (rc.paper - rc.ink) * tex
            mips = [refl]
            while min(mips[-1].shape) > 64:
                mips.append(cv2.pyrDown(mips[-1]))
            self._mips = mips
        return self._mips

    def _vignetting(self) -> np.ndarray:
        if self._shading is None:
            k = self.intrinsics
            x = (np.arange(self.width) - k.cx) / k.fx
            y = (np.arange(self.height) - k.cy) / k.fy
            r2 = x[None, :] ** 2 + y[:, None] ** 2
            r2c = max(float(r2.max()), 1e-9)
            self._shading = (1.0 - self.render_config.vignetting * r2 / r2c).astype(np.float32)
        return self._shading

    # ------------------------------------------------------------------ rendering
    def render(self, target2cam) -> np.ndarray:
        """Image of the board at the pose ``target2cam`` (4x4, m).

        Returns
        -------
        (height, width) uint8 array
        """
        rc = self.render_config
        T = np.asarray(target2cam, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DataError("target2cam must be a finite 4x4 transform.", where="VirtualCamera")
        s = int(rc.supersample)
        H, W = self.height * s, self.width * s
        rays = self._ray_grid()
        Hm = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
        cam_in_target = -T[:3, :3].T @ T[:3, 3]
        facing = cam_in_target[2] < 0  # the printed side is the -z side of the target frame
        refl_bg = np.float32(rc.background)
        if facing and abs(np.linalg.det(Hm)) > 1e-12:
            Hi = np.linalg.inv(Hm).astype(np.float32)
            w = Hi @ rays  # (3, M)
            with np.errstate(divide="ignore", invalid="ignore"):
                X = w[0] / w[2]
                Y = w[1] / w[2]
            behind = ~(w[2] > 0)
            # texture level: texels per sample at the board's centre
            depth = float((T[:3, :3] @ self.board.center + T[:3, 3])[2])
            tilt = abs(float(T[2, 2])) if abs(T[2, 2]) > 0.2 else 0.2
            ratio = rc.texture_px_per_m * depth / (self.intrinsics.fx * s) / np.sqrt(tilt)
            mips = self._texture_pyramid()
            level = int(np.clip(np.floor(np.log2(max(ratio, 1.0))), 0, len(mips) - 1))
            tex = mips[level]
            m0 = rc.sheet_margin * rc.texture_px_per_m
            # level-0 texel u0 covers [u0, u0 + 1) of (X ppm + margin); pyrDown's texel i is
            # centred on level-0 texel 2i, so centre coordinates simply halve per level
            mapx = ((X * rc.texture_px_per_m + m0 - 0.5) / 2 ** level).astype(np.float32)
            mapy = ((Y * rc.texture_px_per_m + m0 - 0.5) / 2 ** level).astype(np.float32)
            mapx[behind] = -10.0
            mapy[behind] = -10.0
            refl = cv2.remap(tex, mapx.reshape(H, W), mapy.reshape(H, W), cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=float(refl_bg))
        else:
            refl = np.full((H, W), refl_bg, np.float32)
        if rc.blur_sigma_px > 0:
            refl = cv2.GaussianBlur(refl, (0, 0), rc.blur_sigma_px * s)
        img = refl.reshape(self.height, s, self.width, s).mean(axis=(1, 3))
        # sensor: irradiance -> electrons -> DN
        e_full = rc.full_well_e
        electrons = img * self._vignetting() * (rc.exposure * 0.8 / rc.paper) * e_full
        electrons = np.maximum(electrons, 0.0)
        noisy = electrons + self.rng.standard_normal(electrons.shape) * np.sqrt(
            electrons + rc.read_noise_e ** 2)
        dn = noisy * (255.0 / e_full) + rc.black_level_dn
        return np.clip(np.rint(dn), 0, 255).astype(np.uint8)

    def capture(self) -> np.ndarray:
        """Grab one image of the current scene (the board where it truly is)."""
        T = np.asarray(self.scene(), dtype=float)
        self.last_target2cam = T.copy()
        return self.render(T)

    def __repr__(self) -> str:
        return (f"VirtualCamera({self.width}x{self.height}, fx={self.intrinsics.fx:.1f} px, "
                f"{self.board.describe()})")


@functools.lru_cache(maxsize=4)
def _ray_grid(w: int, h: int, s: int, K_flat: tuple, dist: tuple) -> np.ndarray:
    """Rays of every sample of a w x h camera (cached: the same lens renders many images)."""
    K = np.array(K_flat, dtype=float).reshape(3, 3)
    dist = np.array(dist, dtype=float)
    off = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(w)[:, None] + off[None, :]).ravel()
    vs = (np.arange(h)[:, None] + off[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    und = cv2.undistortPoints(pts, K, dist, None, None, None, crit).reshape(-1, 2)
    # Newton polish so that projecting the ray gives the sample position to < 1e-4 px
    target = pts.reshape(-1, 2)
    for _ in range(3):
        err = target - project_points(np.column_stack([und, np.ones(len(und))]), K, dist)
        if np.max(np.abs(err)) < 1e-5:
            break
        und = und + err / np.array([K[0, 0], K[1, 1]])
    return np.vstack([und.T, np.ones((1, und.shape[0]))]).astype(np.float32)


# --------------------------------------------------------------------------- rigs


@dataclass
class HandEyeRig:
    """A camera and a board in a virtual cell, with the truth and the engineer's guesses.

    Attributes
    ----------
    setup : {"eye_in_hand", "eye_to_hand"}
    camera : VirtualCamera
    board : CharucoBoardSpec
    X_true : (4, 4) array
        ``cam2flange`` (eye-in-hand) or ``cam2base`` (eye-to-hand), the truth (tests only).
    target_true : (4, 4) array
        ``target2base`` (eye-in-hand) or ``target2flange`` (eye-to-hand), the truth.
    X_nominal, target_nominal : (4, 4) arrays
        What the engineer knows before calibrating (CAD of the mount, a tape measure): a few mm
        and about a degree off the truth. Used to plan the views, never by the solvers.
    intrinsics_nominal : CameraIntrinsics
        The lens' data-sheet intrinsics (focal length, centred principal point, no
        distortion), for planning only.
    """

    setup: str
    camera: VirtualCamera
    board: CharucoBoardSpec
    X_true: np.ndarray
    target_true: np.ndarray
    X_nominal: np.ndarray
    target_nominal: np.ndarray
    intrinsics_nominal: CameraIntrinsics
    meta: dict = field(default_factory=dict)

    @property
    def truth(self) -> dict:
        """Names in the a2b convention: ``cam2flange`` & ``target2base`` or ``cam2base`` &
        ``target2flange``."""
        if self.setup == "eye_in_hand":
            return {"cam2flange": self.X_true, "target2base": self.target_true}
        return {"cam2base": self.X_true, "target2flange": self.target_true}


def _look_at(eye, target, up) -> np.ndarray:
    """cam2world of a camera at ``eye`` looking at ``target`` (OpenCV: z forward, y down)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def _perturb(T, rng, sigma_t, sigma_r) -> np.ndarray:
    D = np.eye(4)
    from scipy.spatial.transform import Rotation

    D[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, sigma_r, 3)).as_matrix()
    D[:3, 3] = rng.normal(0.0, sigma_t, 3)
    return np.asarray(T, float) @ D


def make_rig(cell, setup: str = "eye_in_hand", board: CharucoBoardSpec | None = None,
             intrinsics: CameraIntrinsics | None = None, seed: int | None = None,
             render: RenderConfig | None = None, mount_error=(3e-3, np.radians(1.5))
             ) -> HandEyeRig:
    """A camera and a ChArUco board placed in a virtual cell.

    Eye-in-hand: the camera sits on the flange, 80 mm off its axis and 40 mm out, looking
    along the flange z axis tilted 10° towards it; the board lies face up on the floor about
    0.8 m in front of the robot. Eye-to-hand: the camera stands 1.1 m in front of the robot at
    0.9 m height looking back at the work area; the board is held by the flange, printed side
    out. The true mount deviates from the nominal (CAD) one by ``mount_error`` (σ of the
    translation per axis, m, and of the rotation per axis, rad).

    Parameters
    ----------
    cell : calibkit.sim.VirtualCell
    setup : {"eye_in_hand", "eye_to_hand"}
    board : CharucoBoardSpec, optional
        Default 9 x 7 squares of 30 mm (eye-in-hand) or 7 x 5 of 30 mm (eye-to-hand, a board
        the flange can hold).
    intrinsics : CameraIntrinsics, optional
        True intrinsics (default :func:`default_intrinsics`).
    seed : int, optional
        Default: derived from the cell's seed.
    render : RenderConfig, optional

    Returns
    -------
    HandEyeRig
    """
    if setup not in ("eye_in_hand", "eye_to_hand"):
        raise DataError(f"Unknown hand-eye setup {setup!r}.", where="make_rig",
                        fix="use 'eye_in_hand' (camera on the flange) or 'eye_to_hand' "
                            "(camera fixed in the cell).")
    rng = np.random.default_rng(np.random.SeedSequence([int(cell.seed if seed is None else seed),
                                                        707]))
    intr = intrinsics if intrinsics is not None else default_intrinsics()
    nominal_intr = CameraIntrinsics.from_fov(intr.width, intr.height,
                                             float(np.degrees(2 * np.arctan(intr.width / 2
                                                                            / intr.fx))))
    robot = cell.robot
    if setup == "eye_in_hand":
        board = board or CharucoBoardSpec(9, 7, 0.030, 0.022, "DICT_5X5_100")
        # camera 80 mm off the flange axis, 40 mm out, optical axis tilted 10 deg towards it
        X_nom = se3.trans([0.0, 0.08, 0.04]) @ se3.rot_x(np.radians(10.0)) @ se3.rot_z(np.pi / 2)
        centre = np.array([0.80, 0.10, 0.0])
        tgt_nom = se3.rot_x(np.pi)  # printed side up: target z (into the board) points down
        tgt_nom[:3, 3] = centre - tgt_nom[:3, :3] @ board.center
        X_true = _perturb(X_nom, rng, *mount_error)
        # the board really lies a few mm and a degree of yaw away from where it was put
        moved = se3.trans(centre + [*rng.normal(0, 5e-3, 2), 0.0]) @ se3.rot_z(
            rng.normal(0, np.radians(1.0))) @ se3.trans(-centre)
        T_true = moved @ tgt_nom

        def scene():
            flange2base = robot.true_tool2base(robot.actual())
            return se3.inverse(flange2base @ X_true) @ T_true
    else:
        board = board or CharucoBoardSpec(7, 5, 0.030, 0.022, "DICT_5X5_100")
        X_nom = _look_at([1.25, -0.45, 0.95], [0.70, 0.0, 0.55], [0.0, 0.0, 1.0])
        tgt_nom = se3.rot_x(np.pi)  # printed side out, away from the flange
        tgt_nom[:3, 3] = [0.0, 0.0, 0.015] - tgt_nom[:3, :3] @ board.center
        X_true = _perturb(X_nom, rng, 10e-3, np.radians(1.0))
        T_true = _perturb(tgt_nom, rng, *mount_error)

        def scene():
            flange2base = robot.true_tool2base(robot.actual())
            return se3.inverse(X_true) @ flange2base @ T_true
    cam = VirtualCamera(intr, board, scene, rng, render)
    return HandEyeRig(setup, cam, board, X_true, T_true, X_nom, tgt_nom, nominal_intr,
                      meta={"seed": seed, "mount_error": list(mount_error)})


@dataclass
class CapturedSession:
    """What a hand-eye session on the virtual cell records: the controller's joint readings
    and one image per pose (what a real session exports; files are written by the virtual
    operator, :mod:`calibkit.workflow.virtual.handeye`).

    Attributes
    ----------
    joint_names : list of str
    q : (N, n) array
        Joint readings, rad / m.
    images : list of (H, W) uint8 arrays
    source : str
    """

    joint_names: list
    q: np.ndarray
    images: list
    source: str = ""

    @property
    def n_poses(self) -> int:
        return len(self.q)

    @property
    def pose_ids(self) -> np.ndarray:
        return np.arange(self.n_poses)

    @property
    def image_names(self) -> list:
        return [f"img_{i:03d}.png" for i in range(self.n_poses)]

    def poses_csv(self, image_names=None) -> str:
        """The robot log as CSV text: ``pose, image, <joints...>`` (rad / m)."""
        names = image_names or self.image_names
        lines = ["pose,image," + ",".join(self.joint_names)]
        for k in range(self.n_poses):
            lines.append(f"{k},{names[k]}," + ",".join(f"{v:.12g}" for v in self.q[k]))
        return "\n".join(lines) + "\n"


def capture_session(cell, rig: HandEyeRig, q_cmd, progress: bool = False):
    """Drive the virtual robot through ``q_cmd`` and take one image at each pose.

    What a real session exports and nothing more: the joint readings the controller logs and
    the images. The truth is returned separately for tests and benchmarks.

    Parameters
    ----------
    cell : calibkit.sim.VirtualCell
    rig : HandEyeRig
    q_cmd : (N, n) array
        Joint commands, rad / m.
    progress : bool
        Show a progress bar over the images (:func:`calibkit.workflow.notebook.progress_bar`; silent
        in CI and smoke mode): rendering takes ~0.7 s per 1280×960 image.

    Returns
    -------
    session : CapturedSession
    truth : dict
        ``flange2base`` (N, 4, 4) true flange poses (pinocchio truth), ``target2cam``
        (N, 4, 4) true board poses, ``q_true`` (N, n).
    """
    from calibkit.core.progress import progress_bar

    q_cmd = np.asarray(q_cmd, dtype=float).reshape(-1, len(cell.joint_names))
    readings, images, F, C, qt = [], [], [], [], []
    bar = progress_bar(len(q_cmd), "rendering hand-eye images", enabled=progress)
    for q in q_cmd:
        df = cell.measure_poses(q[None])
        readings.append(df[cell.joint_names].to_numpy(float)[0])
        images.append(rig.camera.capture())
        C.append(rig.camera.last_target2cam)
        qa = cell.robot.actual()
        qt.append(qa)
        F.append(cell.robot.true_tool2base(qa))
        bar.update(1)
    bar.close()
    session = CapturedSession(list(cell.joint_names), np.array(readings), images,
                              source=f"virtual cell ({cell.model.name}, {rig.setup})")
    return session, {"flange2base": np.array(F), "target2cam": np.array(C),
                     "q_true": np.array(qt)}
