"""Reading the leading fields of a serialized ROS message without deserializing it.

Why: `inspect` samples header stamps, image sizes and joint names of thousands of messages; deserializing a
640x480 image only for its stamp would cost a copy of its pixels. A `std_msgs/Header` leads every stamped
message, and the fields after it (an Image's height, width, encoding; a JointState's names) are read straight from
the bytes, in the ROS1 layout or in CDR (ROS2, 4-byte alignment after the 4-byte encapsulation header).
"""

from __future__ import annotations

import struct

from ..constants import NS_PER_S

__all__ = ["RawReader"]


class RawReader:
    """Reads the leading fields of a serialized message without deserializing it (ROS1 or CDR)."""

    __slots__ = ("buf", "pos", "base", "ros1", "u32", "i32")

    def __init__(self, buf: bytes | memoryview, ros1: bool) -> None:
        self.buf = buf
        self.ros1 = ros1
        if ros1:
            self.pos = self.base = 0
            little = True
        else:
            if len(buf) < 4 or buf[0] != 0:
                raise ValueError("not a plain CDR message")
            little = buf[1] in (1, 3)
            self.pos = self.base = 4
        self.u32 = struct.Struct("<I" if little else ">I")
        self.i32 = struct.Struct("<i" if little else ">i")

    def _align4(self) -> None:
        if not self.ros1:
            self.pos += (-(self.pos - self.base)) % 4

    def uint32(self) -> int:
        self._align4()
        (v,) = self.u32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def int32(self) -> int:
        self._align4()
        (v,) = self.i32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.uint32()
        if n > len(self.buf) - self.pos:
            raise ValueError("string runs past the message")
        raw = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        if not self.ros1:
            raw = raw.rstrip(b"\x00")
        return raw.decode("utf-8", errors="replace")

    def strings(self) -> list[str]:
        n = self.uint32()
        if n > len(self.buf) - self.pos:
            raise ValueError("sequence runs past the message")
        return [self.string() for _ in range(n)]

    def header_stamp_ns(self, with_seq: bool) -> int:
        if with_seq:
            self.uint32()
        sec = self.uint32() if self.ros1 else self.int32()
        nsec = self.uint32()
        self.string()  # frame_id
        return sec * NS_PER_S + nsec
