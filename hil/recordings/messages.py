"""The ROS 2 messages a recording holds: their definitions as rosbag2 stores them, and builders for each.

A definition is `ros2msg` text, the way rosbag2's MCAP storage writes a schema: the type's own .msg, then each type
it uses after a line of 80 `=` and `MSG: pkg/Name`. The field lists follow the ROS 2 interface packages (Humble and
later: `std_msgs`, `builtin_interfaces`, `geometry_msgs`, `sensor_msgs`, `tf2_msgs`, `visualization_msgs` with the
texture and mesh-file fields of Humble's Marker, `diagnostic_msgs`), so a subscriber built from the installed
packages reads the bytes `ros2 bag play` republishes. A message here is a plain dict in that layout, which
`mcap_ros2` encodes to CDR. This module knows the messages, not files or the suite's logs.

Sources: the .msg files of ros2/common_interfaces (std_msgs, geometry_msgs, sensor_msgs, visualization_msgs,
diagnostic_msgs), ros2/geometry2 (tf2_msgs) and ros2/rcl_interfaces (builtin_interfaces).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

Message = dict[str, Any]

_SEPARATOR = "=" * 80

#: Every type a recording uses, by its full name, as its own .msg text (constants, then fields).
_MSG: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "std_msgs/String": "string data\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/PointField": (
        "uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\nuint8 INT32   = 5\n"
        "uint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n"
        "string name\nuint32 offset\nuint8 datatype\nuint32 count\n"),
    "sensor_msgs/PointCloud2": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian\n"
        "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"),
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\n"
        "int32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\n"
        "int32 TRIANGLE_LIST=11\n"
        "int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
        "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n"
        "bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\n"
        "sensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n"
        "MeshFile mesh_file\nbool mesh_use_embedded_materials\n"),
    "visualization_msgs/MarkerArray": "Marker[] markers\n",
    "diagnostic_msgs/KeyValue": "string key\nstring value\n",
    "diagnostic_msgs/DiagnosticStatus": (
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n"
        "byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n"),
}

#: The types a recording's topics carry (the others are only used inside them).
POINT_CLOUD = "sensor_msgs/msg/PointCloud2"
TF = "tf2_msgs/msg/TFMessage"
MARKERS = "visualization_msgs/msg/MarkerArray"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
DIAGNOSTIC = "diagnostic_msgs/msg/DiagnosticStatus"
TOPIC_TYPES = (POINT_CLOUD, TF, MARKERS, JOINT_STATE, STRING, DIAGNOSTIC)


def _short(name: str) -> str:
    """"sensor_msgs/msg/PointCloud2" -> "sensor_msgs/PointCloud2" (how a .msg names another type)."""
    pkg, _, msg = name.split("/")
    return f"{pkg}/{msg}"


def _uses(short: str) -> list[str]:
    """The types `short`'s fields name, as full short names (a bare name is of the same package)."""
    pkg = short.split("/")[0]
    out = []
    for line in _MSG[short].splitlines():
        kind = line.split()[0].split("[")[0]
        if "=" in line or kind[0].islower() and "/" not in kind:     # a constant, or a primitive
            continue
        out.append(kind if "/" in kind else f"{pkg}/{kind}")
    return out


def definition(type_name: str) -> str:
    """The `ros2msg` schema text of `type_name` ("sensor_msgs/msg/PointCloud2"): its .msg, then every type it uses."""
    top = _short(type_name)
    order: list[str] = []
    pending = list(_uses(top))
    while pending:
        name = pending.pop(0)
        if name not in order:
            order.append(name)
            pending.extend(_uses(name))
    parts = [_MSG[top]]
    parts += [f"{_SEPARATOR}\nMSG: {name}\n{_MSG[name]}" for name in order]
    return "".join(parts)


# -- builders ----------------------------------------------------------------------------------------------------

def stamp(t_s: float) -> Message:
    """builtin_interfaces/Time of `t_s` seconds (>= 0)."""
    ns = max(0, round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(t_s: float, frame_id: str) -> Message:
    return {"stamp": stamp(t_s), "frame_id": frame_id}


#: sensor_msgs/PointField's datatype for float32
FLOAT32 = 7
#: The fields of a radar point cloud, as `hil.radar.cloud.COLUMNS` orders them: metres, m/s (radial, + away from
#: the module) and dB.
CLOUD_FIELDS = ("x", "y", "z", "doppler", "snr")


def point_cloud(points: np.ndarray, t_s: float, frame_id: str) -> Message:
    """sensor_msgs/PointCloud2 of (N, 5) x, y, z, Doppler, SNR rows: one row of N points, float32 little-endian.
    `is_dense` says whether every value is finite (an SNR the frame did not carry is NaN)."""
    data = np.ascontiguousarray(np.asarray(points, dtype="<f4").reshape(-1, len(CLOUD_FIELDS)))
    step = 4 * len(CLOUD_FIELDS)
    return {
        "header": header(t_s, frame_id), "height": 1, "width": len(data),
        "fields": [{"name": n, "offset": 4 * i, "datatype": FLOAT32, "count": 1} for i, n in enumerate(CLOUD_FIELDS)],
        "is_bigendian": False, "point_step": step, "row_step": step * len(data), "data": data.tobytes(),
        "is_dense": bool(np.isfinite(data).all()),
    }


def cloud_points(message: Any) -> np.ndarray:
    """The (N, 5) float32 rows of a decoded PointCloud2 written by `point_cloud` (its fields checked)."""
    names = [f.name for f in message.fields]
    if names != list(CLOUD_FIELDS) or message.point_step != 4 * len(CLOUD_FIELDS) or message.is_bigendian:
        raise ValueError(f"not a radar cloud: fields {names}, point_step {message.point_step}")
    return np.frombuffer(bytes(message.data), dtype="<f4").reshape(message.height * message.width, len(CLOUD_FIELDS))


def quaternion(r: np.ndarray) -> Message:
    """geometry_msgs/Quaternion of a 3x3 rotation matrix (w >= 0)."""
    m = np.asarray(r, dtype=float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0
    y = math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0
    z = math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(x, m[2, 1] - m[1, 2])
    y = math.copysign(y, m[0, 2] - m[2, 0])
    z = math.copysign(z, m[1, 0] - m[0, 1])
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    return {"x": x / norm, "y": y / norm, "z": z / norm, "w": w / norm}


def _xyz(v: Sequence[float] | np.ndarray) -> Message:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def transform(parent: str, child: str, m: np.ndarray, t_s: float) -> Message:
    """geometry_msgs/TransformStamped: `m` (4x4) takes points in `child` into `parent` (tf2's parent -> child)."""
    return {"header": header(t_s, parent), "child_frame_id": child,
            "transform": {"translation": _xyz(m[:3, 3]), "rotation": quaternion(m[:3, :3])}}


def tf_message(transforms: Iterable[Message]) -> Message:
    return {"transforms": list(transforms)}


def joint_state(names: Sequence[str], q: Sequence[float], qd: Sequence[float], t_s: float) -> Message:
    return {"header": header(t_s, ""), "name": list(names), "position": [float(v) for v in q],
            "velocity": [float(v) for v in qd], "effort": []}


SPHERE, CYLINDER, LINE_LIST, TEXT = 2, 3, 5, 9
DELETE_ALL = 3
Color = tuple[float, float, float, float]


def _marker(t_s: float, frame_id: str, ns: str, id: int, kind: int, *, position: Sequence[float] | np.ndarray,
            orientation: Message | None = None, scale: Sequence[float], color: Color,
            points: Iterable[Sequence[float] | np.ndarray] = (), text: str = "") -> Message:
    r, g, b, a = color
    return {"header": header(t_s, frame_id), "ns": ns, "id": id, "type": kind, "action": 0,
            "pose": {"position": _xyz(position), "orientation": orientation or {"x": 0.0, "y": 0.0, "z": 0.0,
                                                                                 "w": 1.0}},
            "scale": _xyz(scale), "color": {"r": r, "g": g, "b": b, "a": a}, "lifetime": {"sec": 0, "nanosec": 0},
            "frame_locked": False, "points": [_xyz(p) for p in points], "colors": [], "texture_resource": "",
            "texture": {"header": header(0.0, ""), "format": "", "data": b""}, "uv_coordinates": [], "text": text,
            "mesh_resource": "", "mesh_file": {"filename": "", "data": b""}, "mesh_use_embedded_materials": False}


def delete_all(t_s: float, frame_id: str, ns: str) -> Message:
    """A marker that removes every marker of namespace `ns` (a MarkerArray's first, so its stale ones go)."""
    m = _marker(t_s, frame_id, ns, 0, SPHERE, position=(0, 0, 0), scale=(1, 1, 1), color=(0, 0, 0, 0))
    m["action"] = DELETE_ALL
    return m


def capsule_markers(start: np.ndarray, end: np.ndarray, radius: np.ndarray, t_s: float, frame_id: str, ns: str,
                    color: Color) -> list[Message]:
    """Capsules (a cylinder and two end spheres each) of segments start -> end (M, 3) with radii (M,), ids 3k..3k+2."""
    out = []
    for k, (a, b, r) in enumerate(zip(np.asarray(start, float), np.asarray(end, float), np.asarray(radius, float),
                                      strict=True)):
        axis = b - a
        length = float(np.linalg.norm(axis))
        d = 2.0 * float(r)
        if length > 1e-9:
            out.append(_marker(t_s, frame_id, ns, 3 * k, CYLINDER, position=(a + b) / 2.0,
                               orientation=quaternion(_z_to(axis / length)), scale=(d, d, length), color=color))
        out.append(_marker(t_s, frame_id, ns, 3 * k + 1, SPHERE, position=a, scale=(d, d, d), color=color))
        out.append(_marker(t_s, frame_id, ns, 3 * k + 2, SPHERE, position=b, scale=(d, d, d), color=color))
    return out


def text_marker(t_s: float, frame_id: str, ns: str, id: int, position: Sequence[float] | np.ndarray, text: str,
                color: Color, height_m: float = 0.12) -> Message:
    return _marker(t_s, frame_id, ns, id, TEXT, position=position, scale=(0.0, 0.0, height_m), color=color,
                   text=text)


def line_marker(t_s: float, frame_id: str, ns: str, id: int, a: np.ndarray, b: np.ndarray, color: Color,
                width_m: float = 0.02) -> Message:
    return _marker(t_s, frame_id, ns, id, LINE_LIST, position=(0, 0, 0), scale=(width_m, 0.0, 0.0), color=color,
                   points=(a, b))


def marker_array(markers: Iterable[Message]) -> Message:
    return {"markers": list(markers)}


def _z_to(u: np.ndarray) -> np.ndarray:
    """A rotation taking +z onto the unit vector `u` (a cylinder marker's axis is its z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ u)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, u)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def string(text: str) -> Message:
    return {"data": text}


OK, WARN, ERROR = 0, 1, 2


def diagnostic(level: int, name: str, message: str, values: dict[str, object]) -> Message:
    """diagnostic_msgs/DiagnosticStatus (level as a one-byte value) with `values` as key/value strings."""
    return {"level": level, "name": name, "message": message, "hardware_id": "",
            "values": [{"key": k, "value": str(v)} for k, v in values.items()]}
