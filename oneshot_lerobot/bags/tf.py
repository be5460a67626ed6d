"""The TF tree of a bag: the latest transform of every edge, and chain lookups through it.

Why its own module: the converter looks poses up in the tree (ground truth of tracked objects, the cameras'
extrinsics) and the inspector lists its edges; the algebra is the project's one `geometry` module, on ROS's storage
form (x, y, z, qx, qy, qz, qw) where `/tf` delivers it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from ..geometry import compose_xyzw, invert_xyzw, quat_normalize
from .decoders import time_ns

__all__ = ["TfBuffer", "TfEdge", "frame_id", "transform_stamps_ns"]

IDENTITY_POSE_XYZW: Final = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # x y z qx qy qz qw
ROS1_FRAME_PREFIX: Final[str] = "/"
"""ROS1 frame ids may start with '/'; tf2 strips it, so ``/world`` and ``world`` are one frame."""


@dataclass(frozen=True)
class TfEdge:
    """Latest transform of one tree edge: pose of the child in ``parent`` (x y z qx qy qz qw, unit quaternion)."""

    parent: str
    stamp_ns: int
    pose_xyzw: np.ndarray
    static: bool


class TfBuffer:
    """The latest transform of every edge of a TF tree, with chain lookups.

    As in tf2, each child frame has one parent (a child re-published under another parent is moved there),
    leading ``/`` of ROS1 frame ids is dropped, and transforms with a zero or non-finite quaternion are
    rejected (counted in :attr:`rejected`). Unlike tf2 there is no interpolation: :meth:`lookup` composes the
    latest transform of each edge, and :meth:`stamp_of` tells how old the oldest of them is.
    """

    def __init__(self) -> None:
        """Start empty."""
        self._edges: dict[str, TfEdge] = {}  # by child frame
        self.rejected: int = 0

    @staticmethod
    def edges_in(msg: Any) -> set[tuple[str, str]]:
        """``(parent, child)`` pairs a ``tf2_msgs/TFMessage`` carries."""
        return {(frame_id(t.header.frame_id), frame_id(t.child_frame_id)) for t in msg.transforms}

    def add(self, msg: Any, *, static: bool) -> None:
        """Take the transforms of a ``tf2_msgs/TFMessage`` (``static``: from ``/tf_static``, never stale).

        An edge keeps its newest transform by header stamp; an older one arriving later is ignored.
        """
        for stamped in msg.transforms:
            child = frame_id(stamped.child_frame_id)
            t, r = stamped.transform.translation, stamped.transform.rotation
            translation = (float(t.x), float(t.y), float(t.z))
            rotation = quat_normalize(np.array([float(r.x), float(r.y), float(r.z), float(r.w)]))
            if rotation is None or not all(math.isfinite(c) for c in translation):
                self.rejected += 1
                continue
            stamp_ns = time_ns(stamped.header.stamp)
            old = self._edges.get(child)
            if old is not None and not static and not old.static and stamp_ns < old.stamp_ns:
                continue
            pose = np.concatenate([translation, rotation])
            self._edges[child] = TfEdge(frame_id(stamped.header.frame_id), stamp_ns, pose, static)

    @property
    def frames(self) -> set[str]:
        """Every frame seen (as parent or child)."""
        return set(self._edges) | {edge.parent for edge in self._edges.values()}

    def lookup(self, parent: str, child: str) -> np.ndarray | None:
        """Latest pose of ``child`` in ``parent``: (7,) float64 x y z qx qy qz qw, or None if not connected."""
        chain = self._chain(frame_id(parent), frame_id(child))
        if chain is None:
            return None
        up, down = chain
        # parent -> common ancestor is the inverse of the upward edges; ancestor -> child composes downward.
        pose = IDENTITY_POSE_XYZW.copy()
        for edge in up:
            pose = compose_xyzw(pose, invert_xyzw(edge.pose_xyzw))
        for edge in reversed(down):
            pose = compose_xyzw(pose, edge.pose_xyzw)
        return np.asarray(pose, dtype=np.float64)

    def stamp_of(self, parent: str, child: str) -> int | None:
        """The conservative stamp (ns) of :meth:`lookup`: the oldest header stamp among the edges it composes.

        Static edges never go stale, so they only count when the chain has nothing else: the stamp is the oldest
        among the non-static edges, or, for a chain of static edges only, the oldest static stamp (such a chain
        is valid at every time; :meth:`is_static` tells).

        Returns:
            None when ``parent`` and ``child`` are not connected (or are one frame: no edge is composed).
        """
        chain = self._chain(frame_id(parent), frame_id(child))
        if chain is None:
            return None
        edges = [*chain[0], *chain[1]]
        dynamic = [edge.stamp_ns for edge in edges if not edge.static]
        stamps = dynamic or [edge.stamp_ns for edge in edges]
        return min(stamps) if stamps else None

    def is_static(self, parent: str, child: str) -> bool:
        """Whether ``parent`` and ``child`` are connected through static edges only."""
        chain = self._chain(frame_id(parent), frame_id(child))
        return chain is not None and all(edge.static for edge in (*chain[0], *chain[1]))

    def _chain(self, parent: str, child: str) -> tuple[list[TfEdge], list[TfEdge]] | None:
        """Edges from ``parent`` up to the common ancestor, and from ``child`` up to it (None: not connected)."""
        if parent == child:
            return ([], []) if parent in self.frames else None
        up_parent = self._ancestry(parent)
        up_child = self._ancestry(child)
        depth_of = {frame: i for i, (frame, _edge) in enumerate(up_parent)}
        for j, (frame, _edge) in enumerate(up_child):
            if frame in depth_of:
                i = depth_of[frame]
                up = [edge for _frame_id, edge in up_parent[1 : i + 1]]
                down = [edge for _frame_id, edge in up_child[1 : j + 1]]
                return up, down
        return None

    def _ancestry(self, frame: str) -> list[tuple[str, TfEdge | None]]:
        """``frame`` and its ancestors to the root, each with the edge leading *down* to the previous one."""
        path: list[tuple[str, TfEdge | None]] = [(frame, None)]
        seen = {frame}
        edge = self._edges.get(frame)
        while edge is not None and edge.parent not in seen:  # a cycle in bad data stops the walk
            path.append((edge.parent, edge))
            seen.add(edge.parent)
            edge = self._edges.get(edge.parent)
        return path


def frame_id(raw: str) -> str:
    """A frame id as tf2 names it (no leading ``/``)."""
    return str(raw).lstrip(ROS1_FRAME_PREFIX)


def transform_stamps_ns(msg: Any) -> list[int]:
    """Header stamps (ns) of the transforms a ``tf2_msgs/TFMessage`` carries, zero stamps left out."""
    return [s for s in (time_ns(t.header.stamp) for t in msg.transforms) if s]
