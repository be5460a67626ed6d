"""Write ROS1 and ROS2 bags (images, camera info, TF, strings, wrenches, joint states) with `rosbags`.

Why this module exists: the MuJoCo twin and the synthetic fixtures must produce demonstration recordings that
look like what a real cell records with ``rosbag record`` / ``ros2 bag record``, in all three containers the
rest of the pipeline reads (ROS1 ``.bag``, ROS2 MCAP, ROS2 SQLite3), without a ROS installation. ``rosbags``
0.11 can write all three, but leaves a few things to the caller, which this wrapper settles once:

* **Crash safety.** ``rosbags`` writers refuse an existing target and, on an error, leave a half-written,
  index-less bag behind. :class:`BagWriter` writes through the project's ``outputs.atomic_output``: into a hidden
  temporary sibling (``.<name>.partial-<random>/``), renamed onto the target only on a clean exit of the ``with``
  block. On any exception (``KeyboardInterrupt`` included) the temporary is deleted and the target is untouched;
  with ``overwrite=True`` an existing bag (file or folder) is replaced only at that final rename.
* **Type stores.** ROS1 messages are serialized with ``Stores.ROS1_NOETIC`` (which lacks
  ``tf2_msgs/msg/TFMessage``; it is registered here, its MD5 matches the real ROS1 type) and ROS2 messages
  with ``Stores.ROS2_HUMBLE``. The two differ in field names (``CameraInfo.K`` vs ``.k``) and in
  ``Header.seq`` (ROS1 only); the builders below hide that.
* **Latching.** Topics named in ``latched`` (``/tf_static`` by default) get ``latching=1`` in ROS1 and an
  offered QoS profile with ``transient_local`` durability in ROS2, as ``tf2_ros`` static broadcasters do, so
  a player re-publishes them to late subscribers.
* **Speed.** Image payloads go to the serializer as a flat ``uint8`` *view* of the caller's (contiguous)
  array, so the only copies are the ones the serializer and the storage make. 640x480 RGB at 30 Hz for a
  minute is the sizing case.

Units are SI throughout: times are integer nanoseconds (``log_ns`` is the bag's record time, ``stamp_ns`` the
message header stamp), translations in metres, forces in newtons, torques in newton-metres, joint positions in
rad (or m for prismatic joints), velocities in rad/s (m/s), efforts in N*m (N).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Final, Literal, get_args

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..constants import NS_PER_S
from ..errors import OutputExistsError
from ..outputs import atomic_output

__all__ = [
    "DEFAULT_DISTORTION",
    "DEFAULT_LATCHED_TOPICS",
    "IMAGE_ENCODINGS",
    "BagExistsError",
    "BagFormat",
    "BagWriter",
    "Transform",
]

BagFormat = Literal["ros1", "mcap", "sqlite3"]
"""Container: a ROS1 ``.bag`` file, or a ROS2 bag folder stored as MCAP or SQLite3."""

_FORMATS: Final[frozenset[str]] = frozenset(get_args(BagFormat))

ROSBAG2_VERSION: Final[Literal[9]] = 9
"""rosbag2 metadata version written; the ``rosbags`` 0.11 writer only offers 8 or 9 (no Humble-era 5)."""

ROS1_STORE: Final[Stores] = Stores.ROS1_NOETIC
ROS2_STORE: Final[Stores] = Stores.ROS2_HUMBLE

DEFAULT_LATCHED_TOPICS: Final[tuple[str, ...]] = ("/tf_static",)

LATCHED_QOS_DEPTH: Final[int] = 1
"""History depth of the latched (static TF) QoS profile, as ``tf2_ros.StaticTransformBroadcaster`` offers."""

_QOS_DEFAULT_DURATION: Final[QosTime] = QosTime(0, 0)
"""0 s 0 ns means "unspecified" (RMW default, i.e. infinite) for deadline, lifespan and lease duration."""

LATCHED_QOS: Final[Qos] = Qos(
    history=QosHistory.KEEP_LAST,
    depth=LATCHED_QOS_DEPTH,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.TRANSIENT_LOCAL,
    deadline=_QOS_DEFAULT_DURATION,
    lifespan=_QOS_DEFAULT_DURATION,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_QOS_DEFAULT_DURATION,
    avoid_ros_namespace_conventions=False,
)
"""Offered QoS written for latched topics in ROS2 bags."""

ROS1_LATCHED: Final[int] = 1
ROS1_NOT_LATCHED: Final[int] = 0

IS_BIGENDIAN: Final[int] = 0
"""All image payloads are written little-endian."""

IMAGE_ENCODINGS: Final[dict[str, tuple[np.dtype[Any], int]]] = {
    "rgb8": (np.dtype("<u1"), 3),
    "bgr8": (np.dtype("<u1"), 3),
    "mono8": (np.dtype("<u1"), 1),
    "16UC1": (np.dtype("<u2"), 1),
    "32FC1": (np.dtype("<f4"), 1),
}
"""Supported ``sensor_msgs/Image`` encodings: element dtype (little-endian) and channel count."""

DISTORTION_COEFFS_PLUMB_BOB: Final[int] = 5
DEFAULT_DISTORTION: Final[tuple[float, ...]] = (0.0,) * DISTORTION_COEFFS_PLUMB_BOB
DEFAULT_DISTORTION_MODEL: Final[str] = "plumb_bob"

QUATERNION_NORM_TOLERANCE: Final[float] = 1e-2
"""Allowed deviation of ``|q|`` from 1; tf2 warns about denormalized quaternions beyond the same tolerance."""

_VEC3: Final[int] = 3
_QUAT: Final[int] = 4
_MAT3: Final[tuple[int, int]] = (3, 3)

# Message type names (rosbags spells ROS1 types the ROS2 way; the ROS1 writer denormalizes them).
_IMAGE: Final[str] = "sensor_msgs/msg/Image"
_CAMERA_INFO: Final[str] = "sensor_msgs/msg/CameraInfo"
_TF: Final[str] = "tf2_msgs/msg/TFMessage"
_STRING: Final[str] = "std_msgs/msg/String"
_FLOAT64_ARRAY: Final[str] = "std_msgs/msg/Float64MultiArray"
_WRENCH: Final[str] = "geometry_msgs/msg/WrenchStamped"
_JOINT_STATE: Final[str] = "sensor_msgs/msg/JointState"

_TF_MESSAGE_MSG: Final[str] = "geometry_msgs/TransformStamped[] transforms\n"
"""ROS1 definition of ``tf2_msgs/TFMessage`` (absent from ``Stores.ROS1_NOETIC``)."""


class BagExistsError(OutputExistsError):
    """The target bag already exists and ``overwrite`` was not requested."""

    def __init__(self, path: Path) -> None:
        """Build the one-line message naming ``path``."""
        # Not OSError's (errno, strerror, filename) form: its str() would be "[Errno None] ..." instead.
        super().__init__(f"bag already exists: {path} (pass --overwrite to replace it)")
        self.path: Path = path


@dataclass(frozen=True)
class Transform:
    """One stamped transform ``parent -> child`` (pose of ``child`` expressed in ``parent``).

    Attributes:
        stamp_ns: Header stamp, ns since the epoch.
        parent: Parent frame id (``header.frame_id``).
        child: Child frame id (``child_frame_id``).
        translation: Position of the child origin in the parent frame, metres, (3,).
        rotation_xyzw: Unit quaternion (x, y, z, w) rotating child axes into parent axes, (4,).
    """

    stamp_ns: int
    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        """Normalize the vectors to tuples of floats and validate shapes and the quaternion norm."""
        translation = _as_float_tuple(self.translation, _VEC3, "translation")
        rotation = _as_float_tuple(self.rotation_xyzw, _QUAT, "rotation_xyzw")
        norm = math.sqrt(sum(c * c for c in rotation))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise ValueError(f"rotation_xyzw of {self.parent}->{self.child} is not a unit quaternion (|q|={norm:.6g})")
        _check_ns(self.stamp_ns, "stamp_ns")
        object.__setattr__(self, "translation", translation)
        object.__setattr__(self, "rotation_xyzw", rotation)


class BagWriter:
    """Context manager writing one ROS1 or ROS2 bag atomically.

    Example::

        with BagWriter(Path("demo.bag"), "ros1") as bag:
            bag.write_image("/camera/color/image_raw", log_ns=t, stamp_ns=t, frame_id="camera_color_optical_frame",
                            image=rgb, encoding="rgb8")

    Connections are created on the first message of each topic; messages are written in call order. Within a
    topic, ``log_ns`` must not decrease.
    """

    def __init__(
        self,
        path: Path,
        fmt: BagFormat,
        *,
        overwrite: bool = False,
        latched: Collection[str] = DEFAULT_LATCHED_TOPICS,
    ) -> None:
        """Prepare a writer; nothing is created on disk before ``__enter__``.

        Args:
            path: Target. For ``"ros1"`` a file (``demo.bag``); for ``"mcap"``/``"sqlite3"`` a ROS2 bag folder
                (``demo/``, holding ``metadata.yaml`` and ``demo.mcap`` or ``demo.db3``).
            fmt: Container format.
            overwrite: Replace an existing file or folder at ``path`` (only at the final rename).
            latched: Topics recorded as latched (ROS1 ``latching=1``, ROS2 ``transient_local`` QoS).

        Raises:
            ValueError: Unknown ``fmt`` or an unusable ``path``.
            BagExistsError: ``path`` exists and ``overwrite`` is false.
        """
        if fmt not in _FORMATS:
            raise ValueError(f"unknown bag format {fmt!r}; expected one of {sorted(_FORMATS)}")
        path = Path(path)
        if not path.name or path.name in {".", ".."}:
            raise ValueError(f"bag path needs a final name component: {path}")
        if _lexists(path) and not overwrite:
            raise BagExistsError(path)
        self.path: Path = path
        self.fmt: BagFormat = fmt
        self.overwrite: bool = overwrite
        self.latched: frozenset[str] = frozenset(latched)
        self._ros1: bool = fmt == "ros1"
        self._typestore: Typestore = _make_typestore(self._ros1)
        self._types = self._typestore.types
        self._serialize = self._typestore.serialize_ros1 if self._ros1 else self._typestore.serialize_cdr
        self._writer: Rosbag1Writer | Rosbag2Writer | None = None
        self._output: contextlib.AbstractContextManager[Path] | None = None  # the atomic_output being written
        self._connections: dict[str, Connection] = {}
        self._last_log_ns: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._entered: bool = False

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> BagWriter:
        """Open the underlying ``rosbags`` writer on a staged path of ``atomic_output``."""
        if self._entered:
            raise RuntimeError("a BagWriter writes one bag; create a new one instead of re-entering it")
        self._entered = True
        output = atomic_output(self.path, overwrite=self.overwrite, what="bag")
        staged = output.__enter__()
        self._output = output
        try:
            if self._ros1:
                writer: Rosbag1Writer | Rosbag2Writer = Rosbag1Writer(staged)
            else:
                plugin = StoragePlugin.MCAP if self.fmt == "mcap" else StoragePlugin.SQLITE3
                writer = Rosbag2Writer(staged, version=ROSBAG2_VERSION, storage_plugin=plugin)
            writer.open()
            self._writer = writer
        except BaseException as exc:
            self._discard(exc)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        """Finish and publish the bag on a clean exit; otherwise delete everything written."""
        if exc_type is not None:
            self._discard(exc_val)
            return
        try:
            writer, self._writer = self._writer, None
            if writer is not None:
                writer.close()
        except BaseException as exc:
            self._discard(exc)
            raise
        output, self._output = self._output, None
        if output is not None:
            output.__exit__(None, None, None)  # the rename onto ``path``

    def _discard(self, exc: BaseException | None) -> None:
        """Abort the underlying writer and let ``atomic_output`` remove the staging folder; never touches ``path``."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001 - cleanup must go on; the original error is what matters
                pass
        output, self._output = self._output, None
        if output is not None:
            error = exc if exc is not None else RuntimeError("bag writing failed")
            with contextlib.suppress(BaseException):
                output.__exit__(type(error), error, error.__traceback__)

    # ------------------------------------------------------------------ public writers

    def write_image(
        self,
        topic: str,
        *,
        log_ns: int,
        stamp_ns: int,
        frame_id: str,
        image: np.ndarray,
        encoding: str,
    ) -> None:
        """Write a ``sensor_msgs/Image``.

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            stamp_ns: Header stamp, ns.
            frame_id: Optical frame of the camera.
            image: ``rgb8``/``bgr8``: (H, W, 3) uint8; ``mono8``: (H, W) uint8; ``16UC1``: (H, W) uint16
                (depth in mm by ROS convention); ``32FC1``: (H, W) float32 (depth in m).
            encoding: One of :data:`IMAGE_ENCODINGS`.

        Raises:
            ValueError: Unknown encoding, or ``image`` shape/dtype not matching it.
        """
        try:
            dtype, channels = IMAGE_ENCODINGS[encoding]
        except KeyError:
            known = list(IMAGE_ENCODINGS)
            raise ValueError(f"unsupported image encoding {encoding!r}; expected one of {known}") from None
        expected_ndim = 3 if channels > 1 else 2
        if image.ndim != expected_ndim or (channels > 1 and image.shape[2] != channels):
            shape = "(H, W, 3)" if channels > 1 else "(H, W)"
            raise ValueError(f"{encoding} image must have shape {shape}, got {image.shape}")
        if image.dtype.kind != dtype.kind or image.dtype.itemsize != dtype.itemsize:
            raise ValueError(f"{encoding} image must have dtype {dtype.name}, got {image.dtype}")
        height, width = int(image.shape[0]), int(image.shape[1])
        # No copy for a C-contiguous little-endian array: a flat byte view is handed to the serializer.
        data = np.ascontiguousarray(image, dtype=dtype).reshape(-1).view(np.uint8)
        msg = self._types[_IMAGE](
            header=self._header(topic, stamp_ns, frame_id),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=IS_BIGENDIAN,
            step=width * channels * dtype.itemsize,
            data=data,
        )
        self._write(topic, _IMAGE, msg, log_ns)

    def write_camera_info(
        self,
        topic: str,
        *,
        log_ns: int,
        stamp_ns: int,
        frame_id: str,
        width: int,
        height: int,
        K: npt.ArrayLike,  # noqa: N803 - the ROS name of the intrinsic matrix
        D: Sequence[float] = DEFAULT_DISTORTION,  # noqa: N803 - the ROS name of the distortion vector
        distortion_model: str = DEFAULT_DISTORTION_MODEL,
    ) -> None:
        """Write a ``sensor_msgs/CameraInfo`` of an unrectified monocular camera.

        ``R`` is the identity and ``P = [K | 0]`` (no stereo baseline), binning and ROI are left at zero.

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            stamp_ns: Header stamp, ns.
            frame_id: Optical frame of the camera.
            width: Image width, pixels.
            height: Image height, pixels.
            K: (3, 3) intrinsic matrix, pixels.
            D: Distortion coefficients of ``distortion_model``.
            distortion_model: ``plumb_bob`` (5 coefficients) or another ROS model name.

        Raises:
            ValueError: ``K`` is not 3x3.
        """
        k = np.asarray(K, dtype=np.float64)
        if k.shape != _MAT3:
            raise ValueError(f"K must be 3x3, got shape {k.shape}")
        p = np.zeros((3, 4), dtype=np.float64)
        p[:, :3] = k
        arrays = {
            "d": np.ascontiguousarray(D, dtype=np.float64).reshape(-1),
            "k": np.ascontiguousarray(k).reshape(-1),
            "r": np.eye(3, dtype=np.float64).reshape(-1),
            "p": p.reshape(-1),
        }
        if self._ros1:
            arrays = {name.upper(): value for name, value in arrays.items()}
        roi = self._types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        msg = self._types[_CAMERA_INFO](
            header=self._header(topic, stamp_ns, frame_id),
            height=int(height),
            width=int(width),
            distortion_model=distortion_model,
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )
        self._write(topic, _CAMERA_INFO, msg, log_ns)

    def write_tf(self, topic: str, *, log_ns: int, transforms: Sequence[Transform]) -> None:
        """Write a ``tf2_msgs/TFMessage`` (to ``/tf``, or to a latched ``/tf_static``).

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            transforms: Transforms carried by the message, each with its own stamp.
        """
        types = self._types
        stamped = [
            types["geometry_msgs/msg/TransformStamped"](
                header=self._make_header(tf.stamp_ns, tf.parent),
                child_frame_id=tf.child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](*tf.translation),
                    rotation=types["geometry_msgs/msg/Quaternion"](*tf.rotation_xyzw),
                ),
            )
            for tf in transforms
        ]
        self._write(topic, _TF, types[_TF](transforms=stamped), log_ns)

    def write_string(self, topic: str, *, log_ns: int, text: str) -> None:
        """Write a ``std_msgs/String``.

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            text: Payload (UTF-8 encoded in the bag).
        """
        self._write(topic, _STRING, self._types[_STRING](data=text), log_ns)

    def write_float64_array(self, topic: str, *, log_ns: int, values: npt.ArrayLike, label: str = "") -> None:
        """Write a ``std_msgs/Float64MultiArray`` of one dimension (``label`` names it).

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            values: (n,) numbers.
            label: The dimension's label (e.g. what the values are, with their unit).
        """
        data = np.asarray(values, dtype=np.float64).reshape(-1)
        dim = self._types["std_msgs/msg/MultiArrayDimension"](label=label, size=data.size, stride=data.size)
        layout = self._types["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0)
        msg = self._types[_FLOAT64_ARRAY](layout=layout, data=data)
        self._write(topic, _FLOAT64_ARRAY, msg, log_ns)

    def write_wrench(
        self,
        topic: str,
        *,
        log_ns: int,
        stamp_ns: int,
        frame_id: str,
        force: npt.ArrayLike,
        torque: npt.ArrayLike,
    ) -> None:
        """Write a ``geometry_msgs/WrenchStamped``.

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            stamp_ns: Header stamp, ns.
            frame_id: Frame the wrench is expressed in (e.g. the F/T sensor frame).
            force: (3,) force, N.
            torque: (3,) torque, N*m.
        """
        vector3 = self._types["geometry_msgs/msg/Vector3"]
        wrench = self._types["geometry_msgs/msg/Wrench"](
            force=vector3(*_as_float_tuple(force, _VEC3, "force")),
            torque=vector3(*_as_float_tuple(torque, _VEC3, "torque")),
        )
        msg = self._types[_WRENCH](header=self._header(topic, stamp_ns, frame_id), wrench=wrench)
        self._write(topic, _WRENCH, msg, log_ns)

    def write_joint_state(
        self,
        topic: str,
        *,
        log_ns: int,
        stamp_ns: int,
        names: Sequence[str],
        position: npt.ArrayLike,
        velocity: npt.ArrayLike,
        effort: npt.ArrayLike,
    ) -> None:
        """Write a ``sensor_msgs/JointState`` (header ``frame_id`` empty, as ``joint_state_publisher`` does).

        Args:
            topic: Topic name.
            log_ns: Record time, ns.
            stamp_ns: Header stamp, ns.
            names: Joint names.
            position: Positions, rad (m for prismatic joints); empty or one per name.
            velocity: Velocities, rad/s (m/s); empty or one per name.
            effort: Efforts, N*m (N); empty or one per name.

        Raises:
            ValueError: A non-empty vector whose length differs from ``len(names)``.
        """
        names = [str(name) for name in names]
        vectors = {}
        for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
            vec = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
            if vec.size not in (0, len(names)):
                raise ValueError(f"joint_state {field} has {vec.size} values for {len(names)} names")
            vectors[field] = vec
        msg = self._types[_JOINT_STATE](header=self._header(topic, stamp_ns, ""), name=names, **vectors)
        self._write(topic, _JOINT_STATE, msg, log_ns)

    # ------------------------------------------------------------------ internals

    def _header(self, topic: str, stamp_ns: int, frame_id: str) -> Any:
        """Build the ``std_msgs/Header`` of the next message on ``topic`` (ROS1: with its per-topic ``seq``)."""
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        return self._make_header(stamp_ns, frame_id, seq)

    def _make_header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        """Build a ``std_msgs/Header``; ``seq`` is used in ROS1 only (ROS2 headers have none)."""
        sec, nanosec = divmod(_check_ns(stamp_ns, "stamp_ns"), NS_PER_S)
        stamp = self._types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        if self._ros1:
            return self._types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
        return self._types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _connection(self, topic: str, msgtype: str) -> Connection:
        """Return the connection of ``topic``, creating it on first use."""
        conn = self._connections.get(topic)
        if conn is not None:
            if conn.msgtype != msgtype:
                raise ValueError(f"topic {topic} carries {conn.msgtype}, cannot write {msgtype} to it")
            return conn
        writer = self._require_open()
        latched = topic in self.latched
        if isinstance(writer, Rosbag1Writer):
            conn = writer.add_connection(
                topic,
                msgtype,
                typestore=self._typestore,
                latching=ROS1_LATCHED if latched else ROS1_NOT_LATCHED,
            )
        else:
            conn = writer.add_connection(
                topic,
                msgtype,
                typestore=self._typestore,
                offered_qos_profiles=[LATCHED_QOS] if latched else [],
            )
        self._connections[topic] = conn
        return conn

    def _write(self, topic: str, msgtype: str, msg: object, log_ns: int) -> None:
        """Serialize ``msg`` and append it to ``topic`` at record time ``log_ns``."""
        writer = self._require_open()
        _check_ns(log_ns, "log_ns")
        last = self._last_log_ns.get(topic)
        if last is not None and log_ns < last:
            raise ValueError(f"log_ns on {topic} went backwards: {log_ns} < {last}")
        conn = self._connection(topic, msgtype)
        writer.write(conn, log_ns, self._serialize(msg, msgtype))
        self._last_log_ns[topic] = log_ns

    def _require_open(self) -> Rosbag1Writer | Rosbag2Writer:
        if self._writer is None:
            raise RuntimeError("BagWriter is not open; use it as a context manager (with BagWriter(...) as bag:)")
        return self._writer


def _make_typestore(ros1: bool) -> Typestore:
    """Return a fresh type store for the target ROS version (ROS1 gets ``tf2_msgs/msg/TFMessage`` added)."""
    if not ros1:
        return get_typestore(ROS2_STORE)
    store = get_typestore(ROS1_STORE)
    if _TF not in store.types:
        store.register(get_types_from_msg(_TF_MESSAGE_MSG, _TF))
    return store


def _lexists(path: Path) -> bool:
    """Whether anything (including a dangling symlink) is at ``path``."""
    return os.path.lexists(path)


def _check_ns(value: int, name: str) -> int:
    """Validate a non-negative integer nanosecond time and return it as ``int``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer number of nanoseconds, got {type(value).__name__}")
    value = int(value)
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value}")
    return value


def _as_float_tuple(values: npt.ArrayLike, size: int, name: str) -> tuple[float, ...]:
    """Return ``values`` as a tuple of ``size`` finite floats."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size != size:
        raise ValueError(f"{name} must have {size} elements, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return tuple(float(v) for v in arr)
