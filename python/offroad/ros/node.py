"""`offroad ros`: the stack as a live ROS 2 node, where rclpy is installed (a ROS 2 machine,
after `source /opt/ros/humble/setup.bash`).

Wiring only: it subscribes to the camera image, the organised cloud and the odometry (the
topics `offroad bag run` reads), pairs image and cloud by stamp, and hands each pair with the
latest pose to the same `Driver` the bag runner uses, whose `Publisher` publishes the grid,
paths, drivable mask and pose on the same `/offroad/...` topics a bag run writes. Messages are
built by `RclpyTypes`, which makes rclpy's classes from the same fields as `rosbags`' ones.

Parameters (`--ros-args -p NAME:=VALUE`): `image_topic`, `cloud_topic`, `odom_topic`,
`segmenter`, `reasoner`, `goal` ([x, y], map frame; required), `camera_pose` ([x, y, z, roll,
pitch, yaw]), `max_rate` (ticks per second at most, default 5), `sync_tolerance` (s).

Not run here: this machine has no ROS 2. The conversions and the driver are tested through
`rosbags`' message types (tests/test_ros.py); the rclpy glue below is not.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from offroad.ros import messages as m


class RclpyTypes(m.MessageTypes):
    """Builds rclpy messages by type name from the fields `messages` passes: numpy arrays
    become the bytes or lists rclpy's setters take."""

    def __init__(self) -> None:
        self.typestore = None

    def new(self, typename: str, **fields: Any) -> Any:
        package, _, name = typename.split("/")
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
        for k, v in fields.items():
            if isinstance(v, np.ndarray):
                fields[k] = v.tobytes() if v.dtype == np.uint8 else v.tolist()
        return cls(**fields)


def main(args: list[str] | None = None) -> None:  # pragma: no cover - needs a ROS 2 system
    try:
        import rclpy
        from rclpy.node import Node
    except ImportError as e:
        raise ImportError(
            "ros: rclpy is not importable: run `offroad ros` on a ROS 2 machine, after "
            "`source /opt/ros/humble/setup.bash`, with offroad installed in that Python"
        ) from e
    from offroad.perception import make_segmenter
    from offroad.ros.export import ZED_CLOUD, ZED_IMAGE, ZED_ODOM
    from offroad.ros.run import OUTPUTS, Driver, Publisher, camera_transform, make_stack
    from offroad.vlm import make_reasoner

    rclpy.init(args=args)

    class OffroadNode(Node):
        def __init__(self) -> None:
            super().__init__("offroad")
            p = {
                "image_topic": ZED_IMAGE,
                "cloud_topic": ZED_CLOUD,
                "odom_topic": ZED_ODOM,
                "segmenter": "classical",
                "reasoner": "heuristic",
                "goal": [0.0, 0.0],
                "camera_pose": [0.0] * 6,
                "max_rate": 5.0,
                "sync_tolerance": 0.05,
            }
            for k, v in p.items():
                self.declare_parameter(k, v)
            get = lambda k: self.get_parameter(k).value  # noqa: E731
            self.segmenter = make_segmenter(get("segmenter"))
            self.reasoner = make_reasoner(get("reasoner"))
            goal = [float(v) for v in get("goal")]
            if len(goal) != 2:
                raise ValueError(f"goal: expected [x, y] in metres, got {goal!r}")
            self.goal = (goal[0], goal[1])
            self.mount = camera_transform(get("camera_pose"))
            self.period = 1e9 / float(get("max_rate"))
            self.tolerance = int(float(get("sync_tolerance")) * 1e9)
            self.types = RclpyTypes()
            self.pubs = {
                t: self.create_publisher(self._cls(kind), t, 10) for t, kind in OUTPUTS.items()
            }
            self.driver: Driver | None = None
            self.pose: tuple[m.Pose3, str] | None = None
            self.image: tuple[int, Any] | None = None
            self.cloud: tuple[int, Any] | None = None
            self.last_tick = -np.inf
            qos = 5
            image_kind = m.COMPRESSED if "compressed" in get("image_topic") else m.IMAGE
            self.create_subscription(self._cls(image_kind), get("image_topic"), self.on_image, qos)
            self.create_subscription(self._cls(m.CLOUD), get("cloud_topic"), self.on_cloud, qos)
            self.create_subscription(self._cls(m.ODOMETRY), get("odom_topic"), self.on_odom, qos)

        @staticmethod
        def _cls(typename: str) -> Any:
            package, _, name = typename.split("/")
            return getattr(importlib.import_module(f"{package}.msg"), name)

        def send(self, topic: str, msg: Any, _log_time: int) -> None:
            self.pubs[topic].publish(msg)

        def on_odom(self, msg: Any) -> None:
            self.pose = (m.pose_of(msg), str(msg.header.frame_id))

        def on_image(self, msg: Any) -> None:
            self.image = (m.stamp_ns(msg.header), msg)
            self.try_tick()

        def on_cloud(self, msg: Any) -> None:
            self.cloud = (m.stamp_ns(msg.header), msg)
            self.try_tick()

        def try_tick(self) -> None:
            if self.image is None or self.cloud is None or self.pose is None:
                return
            (si, image), (sc, cloud) = self.image, self.cloud
            if abs(si - sc) > self.tolerance or si - self.last_tick < self.period:
                return
            self.image = self.cloud = None
            self.last_tick = si
            pose, frame = self.pose
            if self.driver is None:
                stack = make_stack(self.segmenter, self.reasoner, pose.pose2d, self.goal)
                self.driver = Driver(stack, Publisher(self.types, self.send), self.mount)
            try:
                rgb, points = m.image_to_rgb(image), m.cloud_to_points(cloud)
            except m.MessageError as e:
                self.get_logger().error(f"frame at stamp {si}: {e}")
                return
            if points.shape[:2] != rgb.shape[:2]:
                self.get_logger().error(
                    f"cloud at stamp {sc} is not pixel-aligned with the image: "
                    f"{points.shape[:2]} vs {rgb.shape[:2]}"
                )
                return
            self.driver.tick(rgb, points, str(cloud.header.frame_id), pose, frame, si)

    node = OffroadNode()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()
