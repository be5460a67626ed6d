"""Open any ROS1 / ROS2 bag with ``rosbags`` and make sure every message type in it can be deserialized.

Why this module exists: a converter is handed bags it did not write. ``rosbags.highlevel.AnyReader`` reads all
the containers (ROS1 ``.bag``, ROS2 bag folders in SQLite3 or MCAP storage, and bare ``.mcap`` / ``.db3``
files), but it leaves three things to the caller, which :func:`open_bag` settles once:

* **Type definitions.** ROS1 bags and recent ROS2 bags embed the definition of each type; older ROS2 bags
  (e.g. Humble's SQLite3 storage) embed none. ``AnyReader`` then needs a whole default typestore, and a bag that
  embeds *some* definitions ignores it altogether. Here every type is resolved in this order: the bag's own
  embedded definitions (they describe what was recorded), then the user's ``.msg`` / ``.idl`` files, then the
  standard typestores (the bag's own ROS 2 distribution when its metadata names one, then Humble, then the
  latest; Noetic for ROS1). Only the types a topic needs are added, with their dependencies.
* **Errors up front.** A type nobody defines would otherwise surface as a ``KeyError`` deep inside the
  deserializer at the first message of that topic, possibly minutes into a conversion. :func:`check_types`
  walks each connection's type tree before any message is read and raises :class:`MissingTypeError`, which says
  which type, on which topic, and how to supply it.
* **One-line messages.** A missing path, a folder without ``metadata.yaml``, an empty bag, or a truncated or
  corrupt file raise :class:`BagReadError` whose message says what, where and what to do (no traceback text),
  so the CLI can print it as is.

``.msg`` files: the type name comes from the path ``<pkg>/msg/<Name>.msg`` (the ROS package layout, so a
package's ``msg`` folder can be pointed at as is), unless the file's first line is ``# type: <pkg>/msg/<Name>``,
which wins (for files kept outside a package tree). A ``.msg`` file may append the definitions it depends on in
the concatenated form ROS1 bags and MCAP schemas embed (``=====`` separator lines, then ``MSG: <pkg>/<Name>``).
An ``.idl`` file names its types itself. A folder stands for every ``*.msg`` / ``*.idl`` file below it.

Times are integer nanoseconds; ``reader.messages()`` yields the bag's log (record) time.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Final

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection, Nodetype
from rosbags.interfaces.typing import Fielddefs, Typesdict
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..errors import OneShotError

__all__ = [
    "BagReadError",
    "MissingTypeError",
    "check_types",
    "deserialize",
    "load_msg_definitions",
    "msg_type_name",
    "open_bag",
    "opened_bag",
]

ROS1_SUFFIX: Final[str] = ".bag"
ROS2_FILE_SUFFIXES: Final[frozenset[str]] = frozenset({".mcap", ".db3"})
"""Bare ROS2 storage files ``rosbags`` reads without a ``metadata.yaml``."""

METADATA_FILE: Final[str] = "metadata.yaml"
MSG_SUFFIX: Final[str] = ".msg"
IDL_SUFFIX: Final[str] = ".idl"
MSG_DIR: Final[str] = "msg"

TYPE_LINE: Final[re.Pattern[str]] = re.compile(r"^\s*#\s*type:\s*(\S+)\s*$")
"""Optional first line of a ``.msg`` file naming its type: ``# type: pkg/msg/Name``."""

ARGS_TUPLE: Final[re.Pattern[str]] = re.compile(r"""\(['"](.*?)['"],\)""")
"""A one-element ``args`` tuple rendered into a message, e.g. ``('Header could not be read from file.',)``."""

ROS1_STORES: Final[tuple[Stores, ...]] = (Stores.ROS1_NOETIC,)
ROS2_STORES: Final[tuple[Stores, ...]] = (Stores.ROS2_HUMBLE, Stores.LATEST)
"""Standard stores tried for ROS2 bags, after the bag's own distribution (when its metadata names one)."""

ROLLING: Final[str] = "rolling"

SUPPLY_HINT: Final[str] = "add its .msg file to the recipe's `msg_definitions:` (or pass --msg-def FILE)"
SUPPLY_HINT_PLURAL: Final[str] = (
    "add their .msg files to the recipe's `msg_definitions:` (or pass --msg-def FILE)"
)
CORRUPT_HINT: Final[str] = "the file is truncated or corrupt: copy it again from the recording machine"
REINDEX_HINT: Final[str] = ", or repair it with `rosbag reindex` if only its index is lost"
BAG_KINDS: Final[str] = "a ROS1 .bag file, a ROS2 bag folder holding metadata.yaml, or a bare .mcap/.db3 file"


class BagReadError(OneShotError, ValueError):
    """A bag (or a message definition for it) that cannot be read; the one-line message says what to do."""


class MissingTypeError(BagReadError):
    """A connection's message type (or a type it contains) is defined nowhere.

    Attributes:
        path: The bag.
        missing: ``(type, topic)`` pairs: each undefined type and the first topic that needs it.
    """

    def __init__(self, path: Path, missing: Sequence[tuple[str, str]]) -> None:
        """Build the one-line message naming every undefined type and its topic."""
        listed = ", ".join(f"{msgtype} (topic {topic})" for msgtype, topic in missing)
        plural = len(missing) > 1
        noun = "message types" if plural else "message type"
        verb = "define" if plural else "defines"
        hint = SUPPLY_HINT_PLURAL if plural else SUPPLY_HINT
        super().__init__(
            f"bag {path} uses {noun} {listed} that neither the bag's embedded definitions nor a standard ROS "
            f"typestore {verb}: {hint}"
        )
        self.path: Path = path
        self.missing: tuple[tuple[str, str], ...] = tuple(missing)


# ---------------------------------------------------------------------------------------------- opening


def open_bag(path: Path | str, msg_definitions: Sequence[str | Path] = ()) -> AnyReader:
    """Open a bag for reading, with every type it uses resolved as far as possible.

    The caller closes the returned reader (``reader.close()``), or uses :func:`opened_bag` instead. Call
    :func:`check_types` before reading to learn about undefined types up front.

    Args:
        path: A ROS1 ``.bag`` file, a ROS2 bag folder (holding ``metadata.yaml``), or a bare ``.mcap`` /
            ``.db3`` file.
        msg_definitions: ``.msg`` / ``.idl`` files (or folders of them) for types the bag does not embed.

    Returns:
        An opened ``AnyReader``; ``reader.deserialize(raw, connection.msgtype)`` uses the resolved types.

    Raises:
        BagReadError: Missing or unrecognized path, folder without ``metadata.yaml``, empty, truncated or
            corrupt bag, or an unreadable message definition.
    """
    path = Path(path)
    _check_path(path)
    user_types = load_msg_definitions(msg_definitions)
    # An EMPTY default store: AnyReader wants one for bags without embedded definitions, and would register
    # every type of a full store; only the types the bag needs are added below.
    reader = _open_reader(path, get_typestore(Stores.EMPTY))
    try:
        if reader.message_count == 0:
            raise BagReadError(
                f"bag has no messages: {path} (was the recording stopped before anything was recorded? "
                "record again or pick another bag)"
            )
        _add_user_types(reader.typestore, user_types)
        _add_standard_types(reader)
    except BaseException:
        reader.close()
        raise
    return reader


@contextmanager
def opened_bag(path: Path | str, msg_definitions: Sequence[str | Path] = ()) -> Iterator[AnyReader]:
    """Context manager around :func:`open_bag` that closes the reader on exit."""
    reader = open_bag(path, msg_definitions)
    try:
        yield reader
    finally:
        reader.close()


def _check_path(path: Path) -> None:
    """Reject what ``AnyReader`` would fail on with an unhelpful message (or a bare ``FileNotFoundError``)."""
    if not path.exists():
        raise BagReadError(f"bag not found: {path} (give the path of {BAG_KINDS})")
    if path.is_dir():
        if (path / METADATA_FILE).is_file():
            return
        storage = sorted(p for p in path.iterdir() if p.suffix in ROS2_FILE_SUFFIXES)
        hint = f", or that storage file itself: {storage[0]}" if len(storage) == 1 else ""
        raise BagReadError(
            f"not a ROS2 bag folder: {path} has no {METADATA_FILE} (pass the bag folder that holds "
            f"{METADATA_FILE}{hint})"
        )
    if path.suffix != ROS1_SUFFIX and path.suffix not in ROS2_FILE_SUFFIXES:
        raise BagReadError(f"not a bag file: {path} (expected {BAG_KINDS})")


def _open_reader(path: Path, default_typestore: Typestore) -> AnyReader:
    """Create and open an ``AnyReader``, turning its exceptions into :class:`BagReadError`."""
    try:
        reader = AnyReader([path], default_typestore=default_typestore)
        reader.open()
    except (AnyReaderError, TypesysError, OSError, ValueError, KeyError, IndexError, EOFError) as err:
        # rosbags raises its own errors for most damage, but a cut file can also end in a bare struct or
        # index error; any of them means the same thing to the user.
        hint = CORRUPT_HINT + (REINDEX_HINT if path.suffix == ROS1_SUFFIX else "")
        raise BagReadError(f"cannot read bag {path}: {_reason(err)}; {hint}") from None
    return reader


def _reason(err: BaseException) -> str:
    """One line of text for ``err`` without a trailing period (its type name when it has no text)."""
    text = " ".join(str(err).split())
    text = ARGS_TUPLE.sub(lambda m: m.group(1).rstrip("."), text).rstrip(".")  # rosbags nests err.args reprs
    return text or type(err).__name__


# ---------------------------------------------------------------------------------------------- checking


def check_types(reader: AnyReader, topics: Collection[str] | None = None) -> None:
    """Raise :class:`MissingTypeError` if a connection's type, or a type nested in it, is undefined.

    Args:
        reader: An opened reader from :func:`open_bag`.
        topics: Check only these topics (a bag may carry unrelated topics of exotic types); all by default.

    Raises:
        MissingTypeError: Naming every undefined type and the first topic that needs it.
    """
    missing: dict[str, str] = {}
    for connection in reader.connections:
        if topics is not None and connection.topic not in topics:
            continue
        for msgtype in _undefined(reader.typestore.fielddefs, connection.msgtype):
            missing.setdefault(msgtype, connection.topic)
    if missing:
        raise MissingTypeError(Path(reader.paths[0]), list(missing.items()))


def deserialize(reader: AnyReader, connection: Connection, rawdata: bytes | memoryview) -> object:
    """Deserialize one message, turning a failure into a :class:`BagReadError` that names the topic.

    A failure here means the bytes do not match the definition used: usually a user ``.msg`` file that differs
    from the type that was recorded, or a damaged message.
    """
    try:
        return reader.deserialize(rawdata, connection.msgtype)
    except (AnyReaderError, KeyError, ValueError) as err:
        raise BagReadError(
            f"cannot deserialize a {connection.msgtype} message on {connection.topic} in {reader.paths[0]}: "
            f"{_reason(err)} (if its .msg file came from `msg_definitions:`, it must match the recorded type)"
        ) from None


def _referenced(fields: Fielddefs) -> Iterator[str]:
    """Names of the message types the fields of one type refer to (directly, arrays and sequences too)."""
    for _name, (node, arg) in fields:
        if node == Nodetype.NAME:
            yield arg
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (sub_node, sub_arg), _size = arg
            if sub_node == Nodetype.NAME:
                yield sub_arg


def _undefined(fielddefs: Typesdict, root: str) -> list[str]:
    """Types in the tree of ``root`` (``root`` included) that ``fielddefs`` lacks, in depth-first order."""
    missing: list[str] = []
    seen: set[str] = set()
    stack = [root]
    while stack:
        msgtype = stack.pop()
        if msgtype in seen:
            continue
        seen.add(msgtype)
        if msgtype not in fielddefs:
            missing.append(msgtype)
            continue
        stack.extend(reversed(list(_referenced(fielddefs[msgtype][1]))))
    return missing


# ---------------------------------------------------------------------------------------------- type sources


def _add_standard_types(reader: AnyReader) -> None:
    """Add, from the standard stores in order of preference, the types the bag needs but nothing defined yet."""
    typestore = reader.typestore
    roots = {connection.msgtype for connection in reader.connections}
    for store in _standard_stores(reader):
        missing = {t for root in roots for t in _undefined(typestore.fielddefs, root)}
        if not missing:
            return
        additions = _closure(_standard_typestore(store).fielddefs, missing, typestore.fielddefs)
        if additions:
            typestore.register(additions)


def _standard_stores(reader: AnyReader) -> list[Stores]:
    """Stores to take undefined types from: the bag's own ROS 2 distribution first, when it names one."""
    if not reader.is2:
        return list(ROS1_STORES)
    stores: list[Stores] = []
    distro = getattr(reader.readers[0], "ros_distro", None)
    if distro:
        own = Stores.LATEST if distro == ROLLING else next((s for s in Stores if s.value == f"ros2_{distro}"), None)
        if own is not None:
            stores.append(own)
    stores.extend(s for s in ROS2_STORES if s not in stores)
    return stores


@cache
def _standard_typestore(store: Stores) -> Typestore:
    """A standard store, built once per process (only read from)."""
    return get_typestore(store)


def _closure(source: Typesdict, wanted: Collection[str], present: Typesdict) -> Typesdict:
    """The definitions in ``source`` of ``wanted`` and of everything they contain that ``present`` lacks."""
    additions: Typesdict = {}
    stack = [t for t in wanted if t in source]
    while stack:
        msgtype = stack.pop()
        if msgtype in additions or msgtype in present:
            continue
        additions[msgtype] = source[msgtype]
        stack.extend(t for t in _referenced(source[msgtype][1]) if t in source)
    return additions


def _add_user_types(typestore: Typestore, user_types: Typesdict) -> None:
    """Register the user's types the bag does not define itself (its embedded definitions win)."""
    additions = {name: desc for name, desc in user_types.items() if name not in typestore.fielddefs}
    if not additions:
        return
    try:
        typestore.register(additions)
    except TypesysError as err:
        raise BagReadError(f"cannot use the message definitions from `msg_definitions:`: {_reason(err)}") from None


def load_msg_definitions(sources: Sequence[str | Path]) -> Typesdict:
    """Parse ``.msg`` / ``.idl`` files (folders: every such file below them) into a types dictionary.

    Raises:
        BagReadError: A missing or unparsable file, a ``.msg`` file whose type name cannot be told, or one type
            defined twice with different fields.
    """
    types: Typesdict = {}
    origin: dict[str, Path] = {}
    for source in sources:
        for file in _definition_files(Path(source)):
            for name, desc in _parse_definition(file).items():
                if name in types and _fields_key(types[name]) != _fields_key(desc):
                    raise BagReadError(
                        f"message type {name} is defined twice with different fields: in {origin[name]} and in "
                        f"{file} (keep one of them in `msg_definitions:`)"
                    )
                types.setdefault(name, desc)
                origin.setdefault(name, file)
    return types


def _fields_key(desc: tuple[object, Fielddefs]) -> list[tuple[str, object]]:
    """Comparable form of a type's fields (field names compared case-insensitively, as rosbags does)."""
    return [(name.lower(), fdesc) for name, fdesc in desc[1]]


def _definition_files(source: Path) -> list[Path]:
    """``source`` itself, or the definition files below a folder, sorted for a stable order."""
    if source.is_dir():
        files = sorted(p for p in source.rglob("*") if p.suffix in (MSG_SUFFIX, IDL_SUFFIX) and p.is_file())
        if not files:
            raise BagReadError(
                f"no .msg or .idl files below {source} (fix the folder in the recipe's `msg_definitions:` "
                "or --msg-def)"
            )
        return files
    if not source.is_file():
        raise BagReadError(
            f"message definition not found: {source} (fix the path in the recipe's `msg_definitions:` "
            "or --msg-def)"
        )
    return [source]


def _parse_definition(file: Path) -> Typesdict:
    """Parse one ``.msg`` or ``.idl`` file."""
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise BagReadError(f"cannot read message definition {file}: {_reason(err)}") from None
    try:
        if file.suffix == IDL_SUFFIX:
            return get_types_from_idl(text)
        return get_types_from_msg(text, msg_type_name(file, text))
    except TypesysError as err:
        raise BagReadError(
            f"cannot parse message definition {file}: {_reason(err)} (it must be a ROS .msg or .idl file)"
        ) from None


def msg_type_name(file: Path, text: str) -> str:
    """The type a ``.msg`` file defines: its ``# type:`` first line, else ``<pkg>/msg/<Name>`` from its path.

    Raises:
        BagReadError: Neither is there.
    """
    first_line = text.split("\n", 1)[0]
    if match := TYPE_LINE.match(first_line):
        parts = match.group(1).split("/")
        if len(parts) == 2:  # pkg/Name, the ROS1 spelling
            parts.insert(1, MSG_DIR)
        if len(parts) == 3 and all(parts):
            return "/".join(parts)
        raise BagReadError(f"bad '# type:' line in {file}: {first_line.strip()!r} (write '# type: <pkg>/msg/<Name>')")
    if file.suffix == MSG_SUFFIX and file.parent.name == MSG_DIR and file.parent.parent.name:
        return f"{file.parent.parent.name}/{MSG_DIR}/{file.stem}"
    raise BagReadError(
        f"cannot tell the message type of {file}: put it at <pkg>/msg/<Name>.msg or start it with a "
        "'# type: <pkg>/msg/<Name>' line"
    )
