"""Messages of the 3D view: a `Scene` as a visualization_msgs/MarkerArray, and back.

One MarkerArray per drawn frame, every marker in ``base_link``, stamped with the tick's
time, action ADD, lifetime 0 (until replaced), one id per namespace:

========================  ============  ==================================================
namespace                 type          content
========================  ============  ==================================================
``arm``                   LINE_STRIP    the arm's skeleton (`ArmGeometry.skeleton`)
``arm_joints``            SPHERE_LIST   its joints: shoulder .. wrist centre X
``surface``               TRIANGLE_LIST the patch of the scenario's surface
``desired_path``          LINE_STRIP    X_d at the frames drawn so far
``travelled_path``        LINE_STRIP    X at the frames drawn so far
``contact_force``         ARROW         F_e from X (points: start, tip)
``desired_force``         ARROW         F_d from X
``contact_point``         SPHERE        the surface point nearest X (green in contact)
========================  ============  ==================================================

`marker_points` reads the points of each namespace back, which is what ``report --view``
draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from puma_force_ros.core.visual import Scene
from puma_force_ros.nodes.conversions import BASE_FRAME, ns_to_stamp

__all__ = [
    'MARKER_NAMESPACES',
    'marker_array_msg',
    'marker_points',
    'robot_description_msg',
]

MARKER_NAMESPACES = (
    'arm', 'arm_joints', 'surface', 'desired_path', 'travelled_path', 'contact_force',
    'desired_force', 'contact_point',
)

_ORANGE = (0.95, 0.55, 0.15, 1.0)
_GREY = (0.6, 0.6, 0.65, 1.0)
_SURFACE = (0.35, 0.55, 0.85, 0.45)
_DESIRED = (0.1, 0.7, 0.2, 1.0)
_TRAVELLED = (0.85, 0.15, 0.15, 1.0)
_FORCE = (0.8, 0.1, 0.8, 1.0)
_DESIRED_FORCE = (0.1, 0.6, 0.6, 1.0)
_IN_CONTACT = (0.1, 0.85, 0.1, 1.0)


def _points(values: np.ndarray) -> list[Point]:
    return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            for p in np.asarray(values, dtype=float).reshape(-1, 3)]


def _marker(ns_stamp: int, ns: str, kind: int, points: np.ndarray,
            rgba: Sequence[float], scale: Sequence[float]) -> Marker:
    m = Marker()
    m.header.stamp = ns_to_stamp(ns_stamp)
    m.header.frame_id = BASE_FRAME
    m.ns = ns
    m.id = 0
    m.type = kind
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(s) for s in scale)
    m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]),
                        a=float(rgba[3]))
    m.points = _points(points)
    return m


def _strip(points: np.ndarray) -> np.ndarray:
    """A line strip needs two points: repeat a single one."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.vstack([p, p]) if len(p) == 1 else p


def marker_array_msg(ns: int, frame: Scene, surface_triangles: np.ndarray,
                     desired_path: np.ndarray, travelled_path: np.ndarray) -> MarkerArray:
    """The MarkerArray of one drawn frame.

    Parameters
    ----------
    ns : int
        Stamp [ns], the tick's time.
    frame : Scene
        Arm, arrows and contact point of the tick.
    surface_triangles : np.ndarray
        (m, 3, 3) surface mesh [m] (`puma_force_ros.core.visual.surface_mesh`).
    desired_path, travelled_path : np.ndarray
        (p, 3) X_d and X at the frames drawn so far, this one included [m].
    """
    contact = _IN_CONTACT if frame.in_contact else _GREY
    markers = [
        _marker(ns, 'arm', Marker.LINE_STRIP, frame.skeleton, _ORANGE, (0.04, 0.0, 0.0)),
        _marker(ns, 'arm_joints', Marker.SPHERE_LIST, frame.skeleton[1:], _GREY,
                (0.07, 0.07, 0.07)),
        _marker(ns, 'surface', Marker.TRIANGLE_LIST, surface_triangles, _SURFACE,
                (1.0, 1.0, 1.0)),
        _marker(ns, 'desired_path', Marker.LINE_STRIP, _strip(desired_path), _DESIRED,
                (0.004, 0.0, 0.0)),
        _marker(ns, 'travelled_path', Marker.LINE_STRIP, _strip(travelled_path), _TRAVELLED,
                (0.004, 0.0, 0.0)),
        _marker(ns, 'contact_force', Marker.ARROW, frame.force_arrow, _FORCE,
                (0.012, 0.024, 0.03)),
        _marker(ns, 'desired_force', Marker.ARROW, frame.desired_force_arrow, _DESIRED_FORCE,
                (0.006, 0.012, 0.02)),
        _marker(ns, 'contact_point', Marker.SPHERE, np.zeros(0), contact, (0.025, 0.025, 0.025)),
    ]
    point = markers[-1].pose.position
    point.x, point.y, point.z = (float(v) for v in frame.contact_point)
    return MarkerArray(markers=markers)


def marker_points(msg: Any) -> dict[str, np.ndarray]:
    """The points of each namespace of a MarkerArray, (n, 3) [m] (a sphere: its position).

    Works on rclpy messages and on the decoded objects of rosbags or mcap-ros2-support alike.
    """
    out: dict[str, np.ndarray] = {}
    for m in msg.markers:
        if int(m.type) == Marker.SPHERE:
            p = m.pose.position
            out[m.ns] = np.array([[p.x, p.y, p.z]], dtype=float)
        else:
            out[m.ns] = np.array([[p.x, p.y, p.z] for p in m.points], dtype=float).reshape(-1, 3)
    return out


def robot_description_msg(urdf: str) -> String:
    """std_msgs/String holding the URDF text."""
    return String(data=urdf)
