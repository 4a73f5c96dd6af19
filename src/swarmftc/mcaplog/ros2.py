"""ROS 2 messages of a team, CDR-encoded with rosbags' ROS 2 Humble type store: the same
bytes a ROS 2 node would publish, so Foxglove and ``ros2 bag`` tools read them.

Types: ``geometry_msgs/msg/PoseStamped`` (a robot's pose), ``visualization_msgs/msg/
MarkerArray`` (the 3-D scene), ``std_msgs/msg/Float64MultiArray`` (an observer's residual
norms or thresholds, one entry per robot), ``diagnostic_msgs/msg/DiagnosticArray`` (each
robot's FDI state, with ROS 2 diagnostics' OK/WARN/ERROR/STALE levels) and
``rcl_interfaces/msg/Log`` (events, as ``/rosout``).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

POSE = "geometry_msgs/msg/PoseStamped"
MARKERS = "visualization_msgs/msg/MarkerArray"
ARRAY = "std_msgs/msg/Float64MultiArray"
DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"
LOG = "rcl_interfaces/msg/Log"
TYPES = (POSE, MARKERS, ARRAY, DIAGNOSTICS, LOG)
FRAME = "world"

# diagnostic_msgs/DiagnosticStatus levels (bytes) and rcl_interfaces/Log levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LOG_INFO, LOG_WARN, LOG_ERROR = 20, 30, 40


@cache
def typestore():
    """rosbags' ROS 2 Humble type store (``rosbags``: the ``mcap`` extra)."""
    from ..extras import import_from

    typesys = import_from("mcap", "rosbags.typesys", "MCAP logs (--mcap)")
    return typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)


@cache
def schema_text(typename: str) -> str:
    """The ``ros2msg`` schema of ``typename``: its definition and those it uses."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return text


def encode(msg, typename: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, typename))


def decode(data: bytes, typename: str):
    return typestore().deserialize_cdr(data, typename)


def _t():
    return typestore().types


def stamp(t: float):
    """``builtin_interfaces/msg/Time`` of ``t`` seconds."""
    sec, nanosec = divmod(nanoseconds(t), 10**9)
    return _t()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def nanoseconds(t: float) -> int:
    """``t`` seconds as integer nanoseconds (MCAP's log times)."""
    return round(t * 1e9)


def header(t: float):
    return _t()["std_msgs/msg/Header"](stamp=stamp(t), frame_id=FRAME)


def _pose(x: float, y: float, z: float, yaw: float):
    T = _t()
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z)),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                      w=math.cos(yaw / 2)))


def pose_stamped(t: float, xyz, yaw: float = 0.0):
    """A robot's pose at ``t`` s: position (m) and heading ``yaw`` (rad, about z)."""
    return _t()[POSE](header=header(t), pose=_pose(*xyz, yaw))


def float_array(values, label: str = "robot"):
    """``Float64MultiArray`` of ``values`` (NaN where a robot is not tracked; inf where no
    decision is made), one dimension named ``label``."""
    T = _t()
    v = np.asarray(values, dtype=np.float64)
    dim = T["std_msgs/msg/MultiArrayDimension"](label=label, size=len(v), stride=len(v))
    return T[ARRAY](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
                    data=v)


def color(rgb: str, alpha: float = 1.0):
    return _t()["std_msgs/msg/ColorRGBA"](r=int(rgb[1:3], 16) / 255, g=int(rgb[3:5], 16) / 255,
                                          b=int(rgb[5:7], 16) / 255, a=float(alpha))


def marker(t: float, ns: str, ident: int, kind: str, points=(), colors=(), rgb="#1f77b4",
           scale: float = 0.05, pose=(0.0, 0.0, 0.0), text: str = ""):
    """One ``visualization_msgs/Marker``: ``kind`` a Marker type name (``"SPHERE_LIST"``,
    ``"LINE_STRIP"``, ``"CUBE"``, ``"TEXT_VIEW_FACING"``...), ``points`` (K, 3) m."""
    T = _t()
    M = T["visualization_msgs/msg/Marker"]
    P = T["geometry_msgs/msg/Point"]
    duration = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    return M(header=header(t), ns=ns, id=int(ident), type=getattr(M, kind), action=M.ADD,
             pose=_pose(*pose, 0.0),
             scale=T["geometry_msgs/msg/Vector3"](x=scale, y=scale, z=scale),
             color=color(rgb), lifetime=duration, frame_locked=False,
             points=[P(x=float(a), y=float(b), z=float(c)) for a, b, c in points],
             colors=list(colors), texture_resource="",
             texture=T["sensor_msgs/msg/CompressedImage"](header=header(t), format="",
                                                          data=np.zeros(0, np.uint8)),
             uv_coordinates=[], text=text, mesh_resource="",
             mesh_file=T["visualization_msgs/msg/MeshFile"](filename="",
                                                            data=np.zeros(0, np.uint8)),
             mesh_use_embedded_materials=False)


def marker_array(markers):
    return _t()[MARKERS](markers=list(markers))


def diagnostic_array(t: float, statuses):
    """``statuses``: (name, level, message, {key: value}) per robot."""
    T = _t()
    S, KV = T["diagnostic_msgs/msg/DiagnosticStatus"], T["diagnostic_msgs/msg/KeyValue"]
    return T[DIAGNOSTICS](header=header(t), status=[
        S(level=int(level), name=name, message=message, hardware_id=name,
          values=[KV(key=k, value=str(v)) for k, v in values.items()])
        for name, level, message, values in statuses])


def log(t: float, level: int, name: str, text: str):
    return _t()[LOG](stamp=stamp(t), level=int(level), name=name, msg=text, file="",
                     function="", line=0)


__all__ = ["ARRAY", "DIAGNOSTICS", "LOG", "MARKERS", "POSE", "TYPES", "decode", "encode",
           "schema_text", "typestore"]
