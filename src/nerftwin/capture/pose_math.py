"""Camera poses: convention changes, orientation and centring, known poses from CSV or Middlebury
camera files, relative poses, similarity alignment for evaluation, and metric scale.

Everything here is numpy on (N, 4, 4) matrices; cameras end up camera-to-world in the OpenGL
convention (x right, y up, looking down −z) with world z up, as DESIGN.md asks.

Axis conventions of a camera's own frame (``CONVENTIONS``):

- ``opencv``: x right, y down, looks along +z (COLMAP, OpenCV, ROS optical frames).
- ``opengl``: x right, y up, looks along −z (nerfstudio, Blender, instant-ngp).
- ``ros``: x forward (the viewing direction), y left, z up (REP 103 body frame).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError, PoseError

CONVENTIONS = ("opencv", "opengl", "ros")

# Columns of each convention's camera axes expressed as OpenGL camera axes: R_gl = R_conv @ _TO_OPENGL[conv].
_TO_OPENGL = {
    "opencv": np.diag([1.0, -1.0, -1.0]),
    "opengl": np.eye(3),
    # OpenGL right = −y_ros, up = +z_ros, back = −x_ros (columns, in ROS coordinates).
    "ros": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}

CSV_COLUMNS = ("file", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
"""Required columns of a pose CSV: image file, camera position and camera-to-world quaternion (x, y, z, w)."""
CSV_INTRINSICS = ("fl_x", "fl_y", "cx", "cy")
"""Optional per-row intrinsics columns of a pose CSV, in pixels."""
QUATERNION_TOLERANCE = 1e-3
"""A CSV quaternion whose norm differs from 1 by more than this is refused (a unit quaternion is required)."""


def _as_poses(poses: np.ndarray, name: str = "poses") -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 2:
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)):
        raise InputError(f"{name} must have shape (N, 4, 4) or (N, 3, 4), got {poses.shape}")
    if poses.shape[1] == 3:
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(poses), 1, 4))
        poses = np.concatenate([poses, bottom], axis=1)
    return poses


def invert_rigid(poses: np.ndarray) -> np.ndarray:
    """Inverse of rigid (or similarity) 4×4 transforms, batched.

    Args:
        poses: (N, 4, 4) or (4, 4) with an orthogonal (possibly scaled) rotation block.

    Returns:
        (N, 4, 4) inverses (the same shape as the input for a single matrix).
    """
    single = np.asarray(poses).ndim == 2
    m = _as_poses(poses)
    rot = m[:, :3, :3]
    scale2 = np.einsum("nij,nij->n", rot, rot) / 3.0  # s² of s·R
    inv_rot = np.transpose(rot, (0, 2, 1)) / scale2[:, None, None]
    out = np.tile(np.eye(4), (len(m), 1, 1))
    out[:, :3, :3] = inv_rot
    out[:, :3, 3] = -np.einsum("nij,nj->ni", inv_rot, m[:, :3, 3])
    return out[0] if single else out


def opencv_w2c_to_opengl_c2w(w2c: np.ndarray) -> np.ndarray:
    """COLMAP / OpenCV world-to-camera poses → OpenGL camera-to-world poses.

    Args:
        w2c: (N, 4, 4) or (N, 3, 4) world-to-camera, OpenCV camera axes.

    Returns:
        (N, 4, 4) camera-to-world, OpenGL camera axes (y and z flipped).
    """
    return convert_convention(invert_rigid(_as_poses(w2c, "w2c")), "opencv", "opengl")


def opengl_c2w_to_opencv_w2c(c2w: np.ndarray) -> np.ndarray:
    """OpenGL camera-to-world poses → COLMAP / OpenCV world-to-camera poses (the inverse of the function above).

    Args:
        c2w: (N, 4, 4) or (4, 4) camera-to-world, OpenGL camera axes.

    Returns:
        (N, 4, 4) world-to-camera, OpenCV camera axes.
    """
    return invert_rigid(convert_convention(c2w, "opengl", "opencv"))


def convert_convention(c2w: np.ndarray, source: str, target: str = "opengl") -> np.ndarray:
    """Change the camera-axis convention of camera-to-world poses (positions are unchanged).

    Args:
        c2w: (N, 4, 4) camera-to-world in ``source`` camera axes.
        source, target: one of ``CONVENTIONS``.

    Returns:
        (N, 4, 4) camera-to-world in ``target`` camera axes.
    """
    for name in (source, target):
        if name not in CONVENTIONS:
            raise InputError(f"unknown camera convention {name!r}; use one of {', '.join(CONVENTIONS)}")
    out = _as_poses(c2w, "c2w").copy()
    change = _TO_OPENGL[source] @ _TO_OPENGL[target].T
    out[:, :3, :3] = out[:, :3, :3] @ change
    return out


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking unit direction ``a`` onto ``b`` (the shortest arc).

    Antiparallel inputs give a half turn about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def orient_and_centre(c2w: np.ndarray) -> np.ndarray:
    """The rigid world transform that puts the cameras' mean up vector on +z and their mean centre at 0.

    This is nerfstudio's "up" orientation with "poses" centring, computed once and written into
    the file (``applied_transform``) instead of at load time.

    Args:
        c2w: (N, 4, 4) OpenGL camera-to-world poses (camera up = +y column).

    Returns:
        (4, 4) transform T (old world → new world); apply it as ``T @ c2w``.
    """
    c2w = _as_poses(c2w, "c2w")
    up = c2w[:, :3, 1].mean(axis=0)
    if np.linalg.norm(up) < 1e-6:
        raise PoseError("the cameras' up vectors cancel out; cannot tell which way is up")
    rot = rotation_between(up, np.array([0.0, 0.0, 1.0]))
    transform = np.eye(4)
    transform[:3, :3] = rot
    transform[:3, 3] = -rot @ c2w[:, :3, 3].mean(axis=0)
    return transform


def apply_transform(transform: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """Move camera-to-world poses by a similarity (world → new world), keeping rotations orthonormal.

    Args:
        transform: (4, 4) similarity s·R | t.
        c2w: (N, 4, 4).

    Returns:
        (N, 4, 4): positions scaled, rotated and shifted; rotations rotated only.
    """
    out = np.asarray(transform, dtype=np.float64) @ _as_poses(c2w, "c2w")
    out[:, :3, :3] /= np.linalg.norm(out[:, :3, :3], axis=1, keepdims=True)
    return out


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 3) points moved by a (4, 4) or (3, 4) affine transform."""
    transform = np.asarray(transform, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]


def relative_poses(camera_c2w: np.ndarray, target_c2w: np.ndarray) -> np.ndarray:
    """Camera poses in a (possibly moving) target's frame: M_c→t = M_t→w⁻¹ · M_c→w (003 §3.2.1).

    Args:
        camera_c2w: (N, 4, 4) camera-to-world poses M_c→w.
        target_c2w: (N, 4, 4) target-to-world poses M_t→w at the same instants.

    Returns:
        (N, 4, 4) camera-to-target poses.
    """
    camera_c2w = _as_poses(camera_c2w, "camera poses")
    target_c2w = _as_poses(target_c2w, "target poses")
    if len(camera_c2w) != len(target_c2w):
        raise InputError(f"{len(camera_c2w)} camera poses but {len(target_c2w)} target poses")
    return invert_rigid(target_c2w) @ camera_c2w


# ------------------------------------------------------------------------------- pose CSV files
@dataclass
class PoseTable:
    """Poses read from a CSV file (or a Middlebury camera file, :func:`read_middlebury_par`).

    Attributes:
        files: (N) image file names as written in the file.
        c2w: (N, 4, 4) camera-to-world poses (in the file's convention until converted).
        intrinsics: (N, 4) fl_x, fl_y, cx, cy per row when the file has them, else None.
        lines: (N) line numbers in the file (for messages).
    """

    files: list[str]
    c2w: np.ndarray
    intrinsics: np.ndarray | None
    lines: list[int]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions (x, y, z, w), batched: (N, 4) → (N, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def matrix_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices, batched: (N, 3, 3) → (N, 4)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(rot, dtype=np.float64)).as_quat()


def _read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark dropped); ``what`` names the file in errors."""
    if not path.is_file():
        raise InputError(f"{what} not found: {path}")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(f"{path} is not a UTF-8 text file ({exc})") from exc


def read_pose_csv(path: str | os.PathLike[str]) -> PoseTable:
    """Read ``file, tx, ty, tz, qx, qy, qz, qw`` rows (header required; extra columns ignored).

    (tx, ty, tz) is the camera centre in the world and (qx, qy, qz, qw) the unit quaternion of the
    camera-to-world rotation. Optional ``fl_x, fl_y, cx, cy`` columns give per-row intrinsics.

    Raises:
        InputError: the file does not exist.
        FormatError: a column is missing, a value is not a number, a quaternion is not a unit
            quaternion, or a file is listed twice; the message names the file and the line.
    """
    path = Path(path)
    text = _read_text(path, "pose CSV")
    rows = [
        (i + 1, row)
        for i, row in enumerate(csv.reader(text.splitlines()))
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]
    if not rows:
        raise FormatError(f"{path} is empty; expected a header line {','.join(CSV_COLUMNS)} and one row per image")
    header_line, header = rows[0]
    names = [c.strip().lower() for c in header]
    missing = [c for c in CSV_COLUMNS if c not in names]
    if missing:
        raise FormatError(
            f"{path}:{header_line}: header lacks column(s) {', '.join(missing)}; expected {','.join(CSV_COLUMNS)}"
        )
    has_intrinsics = all(c in names for c in CSV_INTRINSICS)
    numeric = CSV_COLUMNS[1:] + (CSV_INTRINSICS if has_intrinsics else ())
    col = {c: names.index(c) for c in CSV_COLUMNS + (CSV_INTRINSICS if has_intrinsics else ())}
    files: list[str] = []
    values = []
    lines: list[int] = []
    seen: dict[str, int] = {}
    for line, row in rows[1:]:
        if len(row) < len(names):
            raise FormatError(f"{path}:{line}: {len(row)} values for {len(names)} columns")
        name = row[col["file"]].strip()
        if not name:
            raise FormatError(f"{path}:{line}: empty file name")
        if name in seen:
            raise FormatError(f"{path}:{line}: {name} is already listed on line {seen[name]}")
        seen[name] = line
        try:
            numbers = [float(row[col[c]]) for c in numeric]
        except ValueError:
            bad = next(c for c in numeric if not _is_float(row[col[c]]))
            raise FormatError(f"{path}:{line}: column {bad} is {row[col[bad]].strip()!r}, not a number") from None
        if not np.isfinite(numbers).all():
            raise FormatError(f"{path}:{line}: NaN or infinite value")
        q = np.array(numbers[3:7])
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise FormatError(
                f"{path}:{line}: quaternion (qx, qy, qz, qw) has norm {norm:.6g}, not 1; write unit quaternions"
            )
        files.append(name)
        values.append(numbers)
        lines.append(line)
    if not files:
        raise FormatError(f"{path} has a header but no pose rows")
    table = np.array(values)
    c2w = np.tile(np.eye(4), (len(files), 1, 1))
    c2w[:, :3, :3] = quaternion_to_matrix(table[:, 3:7] / np.linalg.norm(table[:, 3:7], axis=1, keepdims=True))
    c2w[:, :3, 3] = table[:, :3]
    intrinsics = table[:, 7:11] if has_intrinsics else None
    if intrinsics is not None and (intrinsics[:, :2] <= 0).any():
        bad = int(np.flatnonzero((intrinsics[:, :2] <= 0).any(axis=1))[0])
        raise FormatError(f"{path}:{lines[bad]}: focal lengths fl_x, fl_y must be positive")
    return PoseTable(files=files, c2w=c2w, intrinsics=intrinsics, lines=lines)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def write_pose_csv(path: str | os.PathLike[str], files: list[str], c2w: np.ndarray) -> Path:
    """Write poses as ``file, tx, ty, tz, qx, qy, qz, qw`` atomically (the format ``read_pose_csv`` reads).

    Args:
        files: (N) image file names.
        c2w: (N, 4, 4) camera-to-world poses (rigid).
    """
    from nerftwin.io.atomic import write_text_atomic

    c2w = _as_poses(c2w, "c2w")
    if len(files) != len(c2w):
        raise InputError(f"{len(files)} file names for {len(c2w)} poses")
    quats = matrix_to_quaternion(c2w[:, :3, :3])
    lines = [",".join(CSV_COLUMNS)]
    for name, pose, q in zip(files, c2w, quats):
        lines.append(",".join([name, *(f"{v:.12g}" for v in pose[:3, 3]), *(f"{v:.12g}" for v in q)]))
    return write_text_atomic(path, "\n".join(lines) + "\n")


# ------------------------------------------------------------ Middlebury multi-view-stereo cameras
MIDDLEBURY_FIELDS = (
    tuple(f"k{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
    + tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
    + ("t1", "t2", "t3")
)
"""The 21 numbers after the image name on each line of a Middlebury ``_par.txt`` file."""
ROTATION_TOLERANCE = 1e-3
"""Largest |RᵀR − I| entry of a Middlebury rotation still accepted (the files print 17 digits)."""
SKEW_TOLERANCE = 1e-6
"""Largest |k12| / k11 (pixel skew) accepted: nerfstudio's cameras have no skew."""


def read_middlebury_par(path: str | os.PathLike[str]) -> PoseTable:
    """Read a Middlebury multi-view-stereo camera file (``*_par.txt``, Seitz et al. 2006).

    The first line is the number of images; then one line per image,
    ``name k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 r12 r13 r21 r22 r23 r31 r32 r33 t1 t2 t3``:
    the projection of a world point X is K·(R X + t) (world-to-camera, OpenCV camera axes, image
    origin top-left). Blank lines are skipped.

    Returns:
        A :class:`PoseTable` whose ``c2w`` (N, 4, 4) is camera-to-world in OpenCV camera axes
        (centre −Rᵀt, rotation Rᵀ, R re-orthonormalised) and ``intrinsics`` (N, 4) fl_x, fl_y, cx, cy.

    Raises:
        InputError: the file does not exist.
        FormatError: a wrong image count, a line without 22 values, a value that is not a number,
            a K that is not an upper-triangular pinhole matrix, an R that is not a rotation
            (det < 0 included), or a name listed twice; the message names the file and the line.
    """
    path = Path(path)
    text = _read_text(path, "Middlebury camera file")
    rows = [(i + 1, line.split()) for i, line in enumerate(text.splitlines()) if line.strip()]
    if not rows:
        raise FormatError(f"{path} is empty; expected the number of images, then one line per image")
    count_line, first = rows[0]
    if len(first) != 1 or not first[0].isdigit() or int(first[0]) < 1:
        raise FormatError(f"{path}:{count_line}: the first line must be the number of images, got {' '.join(first)!r}")
    count = int(first[0])
    body = rows[1:]
    if len(body) > count:
        raise FormatError(f"{path}:{body[count][0]}: line {count_line} announces {count} images, but more lines follow")
    if len(body) < count:
        raise FormatError(f"{path}:{count_line}: announces {count} images but {len(body)} image lines follow")
    files: list[str] = []
    lines: list[int] = []
    c2w = np.tile(np.eye(4), (count, 1, 1))
    intrinsics = np.zeros((count, 4))
    seen: dict[str, int] = {}
    for n, (line, values) in enumerate(body):
        where = f"{path}:{line}"
        if len(values) != 1 + len(MIDDLEBURY_FIELDS):
            raise FormatError(
                f"{where}: {len(values)} values; expected an image name and 21 numbers (K 3×3, R 3×3, t 3)"
            )
        name = values[0]
        if name in seen:
            raise FormatError(f"{where}: {name} is already listed on line {seen[name]}")
        seen[name] = line
        bad = next((k for k, v in enumerate(values[1:]) if not _is_float(v)), None)
        if bad is not None:
            raise FormatError(f"{where}: {MIDDLEBURY_FIELDS[bad]} is {values[1 + bad]!r}, not a number")
        numbers = np.array([float(v) for v in values[1:]])
        if not np.isfinite(numbers).all():
            raise FormatError(f"{where}: NaN or infinite value")
        k, rot, t = numbers[:9].reshape(3, 3), numbers[9:18].reshape(3, 3), numbers[18:]
        if k[2, 2] <= 0 or np.abs(k[[1, 2, 2], [0, 0, 1]]).max() > 1e-9 * k[2, 2]:
            raise FormatError(f"{where}: K is not a pinhole matrix (k21, k31, k32 must be 0 and k33 positive)")
        k = k / k[2, 2]
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            raise FormatError(f"{where}: focal lengths k11, k22 must be positive, got {k[0, 0]:.6g}, {k[1, 1]:.6g}")
        if abs(k[0, 1]) > SKEW_TOLERANCE * k[0, 0]:
            raise FormatError(f"{where}: K has a skew k12 = {k[0, 1]:.6g}; nerfstudio cameras have none")
        error = float(np.abs(rot.T @ rot - np.eye(3)).max())
        if error > ROTATION_TOLERANCE:
            raise FormatError(
                f"{where}: R is not a rotation (|RᵀR − I| = {error:.3g}); write the 9 entries of R row by row"
            )
        if np.linalg.det(rot) < 0:
            raise FormatError(f"{where}: R has determinant {np.linalg.det(rot):.3g}: a reflection, not a rotation")
        u, _, vt = np.linalg.svd(rot)
        rot = u @ vt  # the nearest rotation, so the written poses are rigid to float precision
        c2w[n, :3, :3] = rot.T
        c2w[n, :3, 3] = -rot.T @ t
        intrinsics[n] = (k[0, 0], k[1, 1], k[0, 2], k[1, 2])
        files.append(name)
        lines.append(line)
    return PoseTable(files=files, c2w=c2w, intrinsics=intrinsics, lines=lines)


# ------------------------------------------------------------------------ alignment, evaluation
def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = True) -> np.ndarray:
    """Least-squares similarity taking ``source`` points onto ``target`` points (Umeyama 1991).

    Args:
        source, target: (N, 3) corresponding points, N ≥ 3 and not all on a line.
        with_scale: estimate a scale; otherwise a rigid transform.

    Returns:
        (4, 4) transform T with ``target ≈ T[:3, :3] @ source + T[:3, 3]`` (T[:3, :3] = s·R).
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise InputError(f"umeyama needs two (N, 3) arrays of the same shape, got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise PoseError(f"a similarity alignment needs at least 3 points, got {len(src)}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    var_s = float((xs**2).sum() / len(src))
    if var_s < 1e-24:
        raise PoseError("cannot align: the source points all coincide")
    scale = float(np.trace(np.diag(d) @ sign) / var_s) if with_scale else 1.0
    out = np.eye(4)
    out[:3, :3] = scale * rot
    out[:3, 3] = mu_d - scale * rot @ mu_s
    return out


def rotation_angle_deg(rot_a: np.ndarray, rot_b: np.ndarray) -> np.ndarray:
    """(N,) angle in degrees of the rotation between (N, 3, 3) rotations a and b."""
    rel = np.einsum("nji,njk->nik", np.asarray(rot_a), np.asarray(rot_b))
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


@dataclass
class PoseErrors:
    """Errors of estimated cameras against reference cameras after a similarity alignment.

    Attributes:
        transform: (4, 4) similarity taking the estimated world onto the reference world.
        scale: its scale factor.
        rotation_deg: (N,) rotation error per camera in degrees.
        centre_error: (N,) camera-centre distance per camera, in reference units.
        scene_radius: largest distance of a reference camera centre from their mean.
    """

    transform: np.ndarray
    scale: float
    rotation_deg: np.ndarray
    centre_error: np.ndarray
    scene_radius: float

    def summary(self) -> dict[str, float]:
        """JSON-ready medians and maxima (centre errors also relative to the scene radius)."""
        return {
            "median_rotation_deg": float(np.median(self.rotation_deg)),
            "max_rotation_deg": float(np.max(self.rotation_deg)),
            "median_centre_error": float(np.median(self.centre_error)),
            "max_centre_error": float(np.max(self.centre_error)),
            "median_centre_error_rel": float(np.median(self.centre_error) / self.scene_radius),
            "scale": self.scale,
        }


def pose_errors(estimated_c2w: np.ndarray, reference_c2w: np.ndarray) -> PoseErrors:
    """Align estimated cameras to reference cameras by their centres (Umeyama) and measure the errors.

    Args:
        estimated_c2w, reference_c2w: (N, 4, 4) camera-to-world poses of the same N cameras, in the
            same camera convention.
    """
    est = _as_poses(estimated_c2w, "estimated poses")
    ref = _as_poses(reference_c2w, "reference poses")
    if len(est) != len(ref):
        raise InputError(f"{len(est)} estimated poses but {len(ref)} reference poses")
    transform = umeyama(est[:, :3, 3], ref[:, :3, 3])
    aligned = apply_transform(transform, est)
    centre_error = np.linalg.norm(aligned[:, :3, 3] - ref[:, :3, 3], axis=1)
    radius = float(np.linalg.norm(ref[:, :3, 3] - ref[:, :3, 3].mean(axis=0), axis=1).max())
    scale = float(np.cbrt(np.linalg.det(transform[:3, :3])))
    return PoseErrors(
        transform, scale, rotation_angle_deg(aligned[:, :3, :3], ref[:, :3, :3]), centre_error, max(radius, 1e-12)
    )


# --------------------------------------------------------------------------------- metric scale
def scale_from_distance(centres: np.ndarray, i: int, j: int, metres: float) -> float:
    """Factor that makes the distance between camera centres ``i`` and ``j`` equal ``metres``.

    Args:
        centres: (N, 3) camera centres in the data set's units.
    """
    if metres <= 0 or not np.isfinite(metres):
        raise InputError(f"the known distance must be a positive number of metres, got {metres}")
    n = len(centres)
    for k in (i, j):
        if not 0 <= k < n:
            raise InputError(f"camera index {k} is out of range 0..{n - 1}")
    if i == j:
        raise InputError("the two cameras of a known distance must differ")
    current = float(np.linalg.norm(np.asarray(centres[i]) - np.asarray(centres[j])))
    if current < 1e-9:
        raise PoseError(f"cameras {i} and {j} are at the same place; pick two cameras that moved apart")
    return metres / current


def scale_transform(factor: float) -> np.ndarray:
    """(4, 4) uniform scaling about the world origin."""
    if not factor > 0 or not np.isfinite(factor):
        raise InputError(f"the scale factor must be positive, got {factor}")
    out = np.eye(4)
    out[:3, :3] *= factor
    return out
