"""Conversions between ROS 2 messages and the stack's arrays, for bags (through `rosbags`' message
classes, no ROS install needed) and the live node (through rclpy's): the same functions read
either, since they only read fields, and build either through a `MessageTypes` factory.

Read: `sensor_msgs/Image` (rgb8, bgr8, rgba8, bgra8, mono8) and `CompressedImage` (JPEG, PNG)
to RGB uint8; an organised `sensor_msgs/PointCloud2` (float32 or float64 x, y, z at any offsets,
either byte order) to an (H, W, 3) float32 array, NaN where there is no return, as a ZED
publishes it pixel-aligned with its image; `nav_msgs/Odometry`, `geometry_msgs/PoseStamped` or
`PoseWithCovarianceStamped` to a 3-D pose. Built: `Image` (rgb8, mono8), `PointCloud2`,
`Odometry`, `nav_msgs/OccupancyGrid` (0 free, 100 occupied, -1 never observed; cell (0, 0) at
the grid's origin, rows along +y, as our `[iy, ix]` arrays) and `nav_msgs/Path`.

Bad messages raise `MessageError` naming what is wrong (the caller adds the topic and stamp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import cv2
import numpy as np

from offroad.files import check_image_file
from offroad.planner import FREE, OCCUPIED, OccupancyGrid

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CLOUD = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
GRID = "nav_msgs/msg/OccupancyGrid"
PATH = "nav_msgs/msg/Path"
IMAGE_TYPES = (IMAGE, COMPRESSED)
POSE_TYPES = (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED)

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3}
# sensor_msgs/PointField datatypes
_FLOAT32, _FLOAT64 = 7, 8


class MessageError(ValueError):
    """A message that cannot be converted."""


class MessageTypes:
    """Builds messages by type name ("nav_msgs/msg/Path") and fields: `rosbags`' classes for
    ROS 2 Humble by default."""

    def __init__(self, typestore: Any | None = None):
        if typestore is None:
            typestore = humble()
        self.typestore = typestore

    def new(self, typename: str, **fields: Any) -> Any:
        return self.typestore.types[typename](**fields)


@cache
def humble() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


# --- stamps and headers ------------------------------------------------------------------------


def stamp_ns(header: Any) -> int:
    """A header's stamp in nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def header(types: MessageTypes, ns: int, frame_id: str) -> Any:
    t = types.new(
        "builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
    )
    return types.new("std_msgs/msg/Header", stamp=t, frame_id=frame_id)


def _data(msg: Any) -> np.ndarray:
    """A message's `data` as uint8 bytes, whether numpy (rosbags), bytes, or a list or array of
    numbers (rclpy, the mcap project's decoder)."""
    d = msg.data
    if isinstance(d, np.ndarray):
        return d.view(np.uint8).ravel()
    if isinstance(d, bytes | bytearray | memoryview):
        return np.frombuffer(d, np.uint8)
    # A list or array.array of numbers (signed for a grid's int8 values): their bytes.
    return (np.asarray(d, np.int64) & 0xFF).astype(np.uint8)


# --- images ------------------------------------------------------------------------------------


def image_to_rgb(msg: Any) -> np.ndarray:
    """A `sensor_msgs/Image` or `CompressedImage` as (H, W, 3) uint8 RGB."""
    if hasattr(msg, "format"):  # CompressedImage
        data = _data(msg)
        try:  # its header and integrity first, as for image files
            check_image_file(f"({msg.format!r})", data.tobytes(), "a CompressedImage")
        except ValueError as e:
            raise MessageError(str(e)) from None
        raw = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if raw is None:
            raise MessageError(f"a CompressedImage ({msg.format!r}) that does not decode")
        return cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
    enc = str(msg.encoding)
    if enc not in _CHANNELS:
        raise MessageError(
            f"image encoding {enc!r}: expected one of {', '.join(sorted(_CHANNELS))}"
        )
    h, w, c = int(msg.height), int(msg.width), _CHANNELS[enc]
    step = int(msg.step)
    data = _data(msg)
    if h < 1 or w < 1 or step < w * c or len(data) < step * h:
        raise MessageError(
            f"a {w} x {h} {enc} image needs step >= {w * c} and {step * h} bytes, has step "
            f"{step} and {len(data)} bytes"
        )
    rows = data[: step * h].reshape(h, step)[:, : w * c].reshape(h, w, c)
    if c == 1:
        return np.repeat(rows, 3, axis=2)
    return np.ascontiguousarray(rows[..., [2, 1, 0]] if enc.startswith("bgr") else rows[..., :3])


def _image(types: MessageTypes, pixels: np.ndarray, encoding: str, ns: int, frame_id: str) -> Any:
    h, w = pixels.shape[:2]
    return types.new(
        IMAGE,
        header=header(types, ns, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=pixels[0].size,
        data=np.ascontiguousarray(pixels, np.uint8).ravel(),
    )


def rgb_to_image(types: MessageTypes, rgb: np.ndarray, ns: int, frame_id: str) -> Any:
    return _image(types, rgb, "rgb8", ns, frame_id)


def mask_to_image(types: MessageTypes, mask: np.ndarray, ns: int, frame_id: str) -> Any:
    """A (H, W) bool mask as a mono8 `Image`, 255 where true."""
    return _image(types, mask.astype(np.uint8) * 255, "mono8", ns, frame_id)


def image_to_mask(msg: Any) -> np.ndarray:
    return image_to_rgb(msg)[..., 0] > 127


# --- point clouds ------------------------------------------------------------------------------


def cloud_to_points(msg: Any) -> np.ndarray:
    """An organised `PointCloud2` as (H, W, 3) float32 x, y, z (NaN where no return)."""
    h, w = int(msg.height), int(msg.width)
    fields = {f.name: f for f in msg.fields}
    missing = [a for a in "xyz" if a not in fields]
    if missing:
        raise MessageError(f"a PointCloud2 without the fields {missing} (it has {sorted(fields)})")
    kinds = {a: int(fields[a].datatype) for a in "xyz"}
    if any(k not in (_FLOAT32, _FLOAT64) for k in kinds.values()):
        raise MessageError(f"PointCloud2 x, y, z datatypes {kinds}: expected float32 or float64")
    step, row = int(msg.point_step), int(msg.row_step)
    data = _data(msg)
    end = max(int(fields[a].offset) + (4 if kinds[a] == _FLOAT32 else 8) for a in "xyz")
    if h < 1 or w < 1 or step < end or row < step * w or len(data) < row * h:
        raise MessageError(
            f"a {w} x {h} PointCloud2 needs point_step >= {end}, row_step >= point_step x "
            f"width and row_step x height bytes; has point_step {step}, row_step {row}, "
            f"{len(data)} bytes"
        )
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": list("xyz"),
            "formats": [f"{order}f{4 if kinds[a] == _FLOAT32 else 8}" for a in "xyz"],
            "offsets": [int(fields[a].offset) for a in "xyz"],
            "itemsize": step,
        }
    )
    out = np.empty((h, w, 3), np.float32)
    for r in range(h):
        pts = np.frombuffer(data[r * row : r * row + step * w], dtype, count=w)
        for k, a in enumerate("xyz"):
            out[r, :, k] = pts[a]
    return out


def points_to_cloud(
    types: MessageTypes,
    points: np.ndarray,
    ns: int,
    frame_id: str,
    rgb: np.ndarray | None = None,
) -> Any:
    """(H, W, 3) float32 points (NaN: no return) as an organised `PointCloud2`, with an `rgb`
    field packed as a float like a ZED's when `rgb` is given."""
    h, w = points.shape[:2]
    field = "sensor_msgs/msg/PointField"
    fields = [
        types.new(field, name=a, offset=4 * k, datatype=_FLOAT32, count=1)
        for k, a in enumerate("xyz")
    ]
    step = 12
    cols = [np.ascontiguousarray(points, np.float32).reshape(h, w, 3).view(np.uint8)]
    if rgb is not None:
        packed = (
            (rgb[..., 0].astype(np.uint32) << 16)
            | (rgb[..., 1].astype(np.uint32) << 8)
            | rgb[..., 2].astype(np.uint32)
        )
        fields.append(types.new(field, name="rgb", offset=12, datatype=_FLOAT32, count=1))
        cols.append(packed.reshape(h, w, 1).view(np.uint8))
        step = 16
    data = np.concatenate([c.reshape(h, w, -1) for c in cols], axis=2).ravel()
    return types.new(
        CLOUD,
        header=header(types, ns, frame_id),
        height=h,
        width=w,
        fields=fields,
        is_bigendian=False,
        point_step=step,
        row_step=step * w,
        data=data,
        is_dense=bool(np.isfinite(points).all()),
    )


# --- poses -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pose3:
    """A rigid pose: `rotation` (3, 3) and `translation` (3,), and the forward speed (m/s,
    from an odometry's twist; 0 otherwise)."""

    rotation: np.ndarray
    translation: np.ndarray
    speed: float = 0.0

    @property
    def yaw(self) -> float:
        return math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0]))

    @property
    def pose2d(self) -> tuple[float, float, float]:
        return float(self.translation[0]), float(self.translation[1]), self.yaw

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points in this pose's frame, in its parent's (NaN stays NaN)."""
        p = points.reshape(-1, 3).astype(np.float64) @ self.rotation.T + self.translation
        return p.astype(np.float32).reshape(points.shape)

    def __matmul__(self, other: Pose3) -> Pose3:
        return Pose3(
            self.rotation @ other.rotation,
            self.rotation @ other.translation + self.translation,
            self.speed,
        )


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise MessageError(f"orientation ({x}, {y}, {z}, {w}) is not a rotation quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_of(msg: Any) -> Pose3:
    """The pose of an `Odometry`, `PoseStamped` or `PoseWithCovarianceStamped` (its child
    frame in its header's frame), with the odometry's forward speed."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    p, q = pose.position, pose.orientation
    t = np.array([float(p.x), float(p.y), float(p.z)])
    if not np.isfinite(t).all():
        raise MessageError(f"position {t.tolist()} is not finite")
    speed = float(msg.twist.twist.linear.x) if hasattr(msg, "twist") else 0.0
    return Pose3(quaternion_matrix(float(q.x), float(q.y), float(q.z), float(q.w)), t, speed)


def _pose_msg(types: MessageTypes, x: float, y: float, z: float, yaw: float) -> Any:
    return types.new(
        "geometry_msgs/msg/Pose",
        position=types.new("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z)),
        orientation=types.new(
            "geometry_msgs/msg/Quaternion",
            x=0.0,
            y=0.0,
            z=math.sin(yaw / 2),
            w=math.cos(yaw / 2),
        ),
    )


def odometry(
    types: MessageTypes,
    pose: tuple[float, float, float],
    speed: float,
    ns: int,
    frame_id: str = "map",
    child: str = "base_link",
    z: float = 0.0,
) -> Any:
    """An `Odometry` for a planar pose (x, y, heading) and forward speed."""
    vec = "geometry_msgs/msg/Vector3"
    twist = types.new(
        "geometry_msgs/msg/Twist",
        linear=types.new(vec, x=float(speed), y=0.0, z=0.0),
        angular=types.new(vec, x=0.0, y=0.0, z=0.0),
    )
    return types.new(
        ODOMETRY,
        header=header(types, ns, frame_id),
        child_frame_id=child,
        pose=types.new(
            "geometry_msgs/msg/PoseWithCovariance",
            pose=_pose_msg(types, pose[0], pose[1], z, pose[2]),
            covariance=np.zeros(36),
        ),
        twist=types.new(
            "geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)
        ),
    )


# --- the stack's outputs -----------------------------------------------------------------------


def grid_to_msg(types: MessageTypes, grid: OccupancyGrid, ns: int, frame_id: str = "map") -> Any:
    """The grid as a `nav_msgs/OccupancyGrid`: 0 free, 100 occupied, -1 never observed."""
    cells = grid.to_array()
    data = np.full(cells.shape, -1, np.int8)
    data[cells == FREE] = 0
    data[cells == OCCUPIED] = 100
    h, w = cells.shape
    t = header(types, ns, frame_id)
    info = types.new(
        "nav_msgs/msg/MapMetaData",
        map_load_time=t.stamp,
        resolution=float(grid.cell_size),
        width=w,
        height=h,
        origin=_pose_msg(types, grid.origin[0], grid.origin[1], 0.0, 0.0),
    )
    return types.new(GRID, header=t, info=info, data=data.ravel())


def msg_to_cells(msg: Any) -> np.ndarray:
    """An `OccupancyGrid` message's data as (H, W) cell codes of ours (FREE, OCCUPIED,
    UNKNOWN)."""
    from offroad.planner import UNKNOWN

    w, h = int(msg.info.width), int(msg.info.height)
    d = _data(msg).view(np.int8)
    if len(d) != w * h:
        raise MessageError(f"an OccupancyGrid of {w} x {h} cells with {len(d)} values")
    out = np.full(w * h, UNKNOWN, np.uint8)
    out[d == 0] = FREE
    out[d == 100] = OCCUPIED
    return out.reshape(h, w)


def path_msg(types: MessageTypes, poses: np.ndarray, ns: int, frame_id: str = "map") -> Any:
    """(K, 2) or (K, >= 3) poses (x, y[, heading]) as a `nav_msgs/Path`; without headings,
    each pose faces the next."""
    poses = np.asarray(poses, np.float64)
    poses = poses.reshape(len(poses), -1) if len(poses) else np.zeros((0, 2))
    if poses.shape[1] >= 3:
        yaw = poses[:, 2]
    elif len(poses) > 1:
        d = np.diff(poses[:, :2], axis=0)
        yaw = np.arctan2(d[:, 1], d[:, 0])
        yaw = np.append(yaw, yaw[-1])
    else:
        yaw = np.zeros(len(poses))
    return types.new(
        PATH,
        header=header(types, ns, frame_id),
        poses=[
            types.new(
                POSE_STAMPED,
                header=header(types, ns, frame_id),
                pose=_pose_msg(types, p[0], p[1], 0.0, float(a)),
            )
            for p, a in zip(poses, yaw, strict=True)
        ],
    )


def path_xy(msg: Any) -> np.ndarray:
    """A `nav_msgs/Path` as (K, 3) x, y, heading."""
    out = [pose_of(p).pose2d for p in msg.poses]
    return np.array(out, np.float64).reshape(-1, 3)
