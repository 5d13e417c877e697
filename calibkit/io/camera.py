"""Camera files: images (PNG / JPEG / BMP / TIFF) and camera intrinsics (OpenCV YAML / JSON).

:func:`read_image` reads one image as a grey-level uint8 array (colour is converted; 16-bit
images are scaled to 8 bits). :func:`read_intrinsics` reads a camera calibration in the
formats OpenCV and ROS write:

- OpenCV ``cv::FileStorage`` YAML / JSON / XML (``%YAML:1.0``, ``!!opencv-matrix``):
  ``camera_matrix`` (or ``cameraMatrix``, ``K``), ``dist_coeffs`` (or
  ``distortion_coefficients``, ``distCoeffs``, ``D``), ``image_width`` and ``image_height``
  (or ``image_size: [w, h]``);
- plain YAML / JSON with the same keys, matrices as nested lists or ROS ``camera_info``
  ``{rows, cols, data}`` blocks.

Units: pixels; distortion in OpenCV's order ``k1, k2, p1, p2[, k3]``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calibkit.core.errors import DataError, yaml_problem

__all__ = ["IMAGE_SUFFIXES", "sniff_image", "read_image", "sniff_intrinsics", "read_intrinsics",
           "write_intrinsics"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_MAGIC = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"BM", b"II*\x00", b"MM\x00*")
_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "intrinsic_matrix", "k")
_D_KEYS = ("dist_coeffs", "distortion_coefficients", "distCoeffs", "D", "distortion", "d")


def sniff_image(path) -> bool:
    """True when the file starts like a PNG, JPEG, BMP or TIFF image."""
    with open(path, "rb") as f:
        head = f.read(8)
    return any(head.startswith(m) for m in _MAGIC)


def read_image(path) -> np.ndarray:
    """One image as a grey-level (H, W) uint8 array.

    Raises
    ------
    DataError
        Missing file, not an image OpenCV can decode, an empty or tiny image.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError("Image file not found.", where=str(path), fix="give the image's path.")
    buf = np.frombuffer(path.read_bytes(), np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise DataError("Not an image OpenCV can read (PNG, JPEG, BMP, TIFF).", where=str(path),
                        fix="export the camera images as PNG or JPEG.")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint16:
        img = (img / 257.0).round().astype(np.uint8)
    elif img.dtype != np.uint8:
        raise DataError(f"Unsupported image pixel type {img.dtype}.", where=str(path),
                        fix="export 8- or 16-bit images.")
    if min(img.shape[:2]) < 32:
        raise DataError(f"Image of {img.shape[1]}x{img.shape[0]} px: too small for a board.",
                        where=str(path), fix="export the camera's full images.")
    return img


def sniff_intrinsics(path) -> bool:
    """True for a YAML / JSON / XML file that mentions a camera matrix."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml", ".json", ".xml"):
        return False
    text = path.read_text(encoding="utf-8", errors="replace")[:20000]
    return any(k in text for k in ("camera_matrix", "cameraMatrix", "intrinsic_matrix"))


def _as_matrix(v, where: str, name: str) -> np.ndarray:
    if isinstance(v, dict) and "data" in v:
        a = np.asarray(v["data"], float)
        if "rows" in v and "cols" in v:
            a = a.reshape(int(v["rows"]), int(v["cols"]))
        return a
    try:
        return np.asarray(v, float)
    except (TypeError, ValueError):
        raise DataError(f"{name} is not numbers.", where=where,
                        fix="give the matrix as a list of rows (or rows/cols/data).") from None


def _from_filestorage(path: Path) -> dict | None:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        return None
    if not fs.isOpened():
        return None
    out = {}
    try:
        for k in _K_KEYS + _D_KEYS:
            node = fs.getNode(k)
            if not node.empty():
                m = node.mat() if node.isMap() else np.asarray(
                    [node.at(i).real() for i in range(node.size())], float)
                if m is not None:
                    out.setdefault("K" if k in _K_KEYS else "D", m)
        for k in ("image_width", "width"):
            n = fs.getNode(k)
            if not n.empty():
                out["width"] = n.real()
        for k in ("image_height", "height"):
            n = fs.getNode(k)
            if not n.empty():
                out["height"] = n.real()
        n = fs.getNode("image_size")
        if not n.empty() and n.isSeq():
            out["size"] = [n.at(0).real(), n.at(1).real()]
    finally:
        fs.release()
    return out if "K" in out else None


def read_intrinsics(path):
    """Camera intrinsics from an OpenCV / ROS / plain YAML or JSON file.

    Returns
    -------
    calibkit.core.vision.CameraIntrinsics

    Raises
    ------
    DataError
        No camera matrix, a matrix that is not 3×3 with positive focal lengths, no image
        size, more than 5 distortion coefficients, an unreadable file.
    """
    import yaml

    from calibkit.core.vision import CameraIntrinsics

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise DataError("Intrinsics file not found.", where=where, fix="give its path.")
    text = path.read_text(encoding="utf-8", errors="replace")
    found = _from_filestorage(path) if ("opencv" in text or text.startswith("%YAML")
                                        or path.suffix.lower() == ".xml") else None
    if found is None:
        try:
            doc = yaml.safe_load(text.replace("%YAML:1.0", "", 1))
        except yaml.YAMLError as e:
            what, at = yaml_problem(e, where)
            raise DataError(f"Not YAML / JSON: {what}.", where=at,
                            fix="write the calibration with cv::FileStorage or as JSON.") from None
        if not isinstance(doc, dict):
            raise DataError("The intrinsics file is not a mapping of keys.", where=where,
                            fix="keys camera_matrix, dist_coeffs, image_width, image_height.")
        found = {}
        for k in _K_KEYS:
            if k in doc:
                found["K"] = _as_matrix(doc[k], where, k)
                break
        for k in _D_KEYS:
            if k in doc:
                found["D"] = _as_matrix(doc[k], where, k)
                break
        for k, dst in (("image_width", "width"), ("width", "width"),
                       ("image_height", "height"), ("height", "height")):
            if k in doc and dst not in found:
                found[dst] = doc[k]
        if "image_size" in doc:
            found["size"] = list(doc["image_size"])
    if "K" not in found:
        raise DataError("No camera matrix in the intrinsics file.", where=where,
                        fix="name it camera_matrix (3×3: fx 0 cx / 0 fy cy / 0 0 1, px).")
    K = np.asarray(found["K"], float)
    if K.size != 9:
        raise DataError(f"The camera matrix has {K.size} numbers, not 9 (3×3).", where=where,
                        fix="give the 3×3 camera matrix.")
    K = K.reshape(3, 3)
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0
            and np.allclose(K[2], [0, 0, 1])):
        raise DataError("The camera matrix is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with "
                        "positive focal lengths.", where=where, fix="check the matrix.")
    D = np.asarray(found.get("D", np.zeros(5)), float).ravel()
    if D.size > 5 and np.any(D[5:] != 0):
        raise DataError(f"{D.size} distortion coefficients: calibkit uses OpenCV's 5 "
                        "(k1, k2, p1, p2, k3).", where=where,
                        fix="recalibrate with the standard model, or leave the intrinsics to "
                            "the step (they are calibrated from the images).")
    D = D[:5]
    if "size" in found:
        w, h = found["size"][:2]
    else:
        w, h = found.get("width"), found.get("height")
    if w is None or h is None:
        raise DataError("No image size in the intrinsics file.", where=where,
                        fix="add image_width and image_height (px).")
    if not np.all(np.isfinite(D)):
        raise DataError("Distortion coefficients are not finite.", where=where,
                        fix="check dist_coeffs.")
    try:
        w, h = float(w), float(h)
    except (TypeError, ValueError):
        raise DataError(f"The image size {w!r} x {h!r} is not a number of pixels.", where=where,
                        fix="give image_width and image_height as whole numbers (px).") from None
    if not (np.isfinite([w, h]).all() and w == int(w) and h == int(h) and 0 < w < 1e6
            and 0 < h < 1e6):
        raise DataError(f"The image size {w:g} x {h:g} px is not a camera's.", where=where,
                        fix="give image_width and image_height as whole numbers (px).")
    return CameraIntrinsics(int(w), int(h), K, D)


def write_intrinsics(path, intrinsics) -> Path:
    """Write intrinsics as OpenCV FileStorage YAML (what :func:`read_intrinsics` reads)."""
    path = Path(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(intrinsics.width))
    fs.write("image_height", int(intrinsics.height))
    fs.write("camera_matrix", np.asarray(intrinsics.camera_matrix, float))
    fs.write("dist_coeffs", np.asarray(intrinsics.dist_coeffs, float).reshape(1, -1))
    fs.release()
    return path
