"""Opening bags of any format with rosbags ``AnyReader``, with every failure as a clear BagError.

ROS 1 ``.bag`` files and ROS 2 bag directories (sqlite3 or mcap storage) are read through the
same calls. Whatever goes wrong inside rosbags, sqlite or the deserializer (truncation, corrupt
chunk, missing type definition) surfaces as :class:`~prlp.errors.BagError` with a message that
names the bag and, where known, the topic.
"""

from __future__ import annotations

import errno
import hashlib
import sqlite3
import struct
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prlp.bags.write import Format
from prlp.errors import BagError, located

# Errors rosbags and its storage back-ends raise on damaged input (besides their own types).
_LOW_LEVEL = (
    sqlite3.Error,
    struct.error,
    EOFError,
    OverflowError,
    MemoryError,
    OSError,
    KeyError,
    IndexError,
    ValueError,
    UnicodeDecodeError,
    AssertionError,
)


def _rosbags_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    errors: tuple[type[BaseException], ...] = (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        TypesysError,
        *_LOW_LEVEL,
    )
    try:  # rosbags reads sqlite3 bags through apsw
        import apsw

        errors += (apsw.Error,)
    except ImportError:  # pragma: no cover
        pass
    return errors


_TRANSIENT_ERRNOS = {
    errno.EIO,
    errno.ETIMEDOUT,
    errno.EAGAIN,
    errno.ESTALE,
    errno.ENOSPC,
    errno.ECONNRESET,
    errno.EHOSTUNREACH,
    errno.ENETUNREACH,
    errno.EINTR,
}


def transient(exc: BaseException) -> bool:
    """Whether an error is the machine's (I/O, network, interruption), not the bag's.

    Such errors are never turned into a :class:`BagError`: they fail the run and the bag is
    retried, instead of quarantining a good bag for an NFS hiccup.
    """
    if isinstance(exc, TimeoutError | ConnectionError | InterruptedError | BlockingIOError):
        return True
    if isinstance(exc, PermissionError):
        return True
    return isinstance(exc, OSError) and exc.errno in _TRANSIENT_ERRNOS


def _describe(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def bag_format(path: str | Path) -> Format:
    """The format of a bag: ``ros1`` (a ``.bag`` file), ``sqlite3`` or ``mcap`` (ROS 2 folders).

    Raises:
        BagError: The path does not exist or is not a recognisable bag.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(located(path, "no such bag"))
    if path.is_file():
        if path.suffix == ".bag":
            return "ros1"
        raise BagError(located(path, "not a bag: expected a ROS 1 .bag file or a ROS 2 directory"))
    meta = path / "metadata.yaml"
    if not meta.exists():
        raise BagError(located(path, "not a ROS 2 bag: metadata.yaml is missing"))
    text = meta.read_text(errors="replace")
    if "storage_identifier: mcap" in text or any(path.glob("*.mcap")):
        return "mcap"
    if "storage_identifier: sqlite3" in text or any(path.glob("*.db3")):
        return "sqlite3"
    raise BagError(located(path, "ROS 2 bag with an unknown storage plugin"))


def bag_files(path: str | Path) -> list[Path]:
    """The files making up a bag (the file itself, or a ROS 2 folder's files in name order)."""
    path = Path(path)
    return [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())


def bag_id(path: str | Path, chunk: int = 1 << 20) -> str:
    """Content hash of a bag: sha256 over its bytes (a file) or framed files (a folder), streamed.

    A ``.bag`` file's id is the sha256 of its bytes (what ``sha256sum`` prints). A folder
    (ROS 2) hashes a marker, then per file its relative name and size before its bytes, so that
    no two different folders, nor a folder and a file, can share an id (an empty folder is not
    an empty file; ``a`` + ``bc`` is not ``ab`` + ``c``).

    Args:
        path: The bag file or folder.
        chunk: Read size (bytes).

    Returns:
        ``"sha256:<hex>"``.
    """
    path = Path(path)
    digest = hashlib.sha256()
    folder = path.is_dir()
    if folder:
        digest.update(b"prlp-bag-folder\0")
    for file in bag_files(path):
        if folder:
            name = file.relative_to(path).as_posix().encode()
            digest.update(name + b"\0" + str(file.stat().st_size).encode() + b"\0")
        with file.open("rb") as fh:
            while block := fh.read(chunk):
                digest.update(block)
    return "sha256:" + digest.hexdigest()


@contextmanager
def open_bag(path: str | Path) -> Iterator[Any]:
    """Open a bag with ``AnyReader``; failures become :class:`BagError` naming the bag.

    Args:
        path: A ROS 1 ``.bag`` file or a ROS 2 bag directory.

    Yields:
        The open ``rosbags.highlevel.AnyReader``.

    Raises:
        BagError: Not a bag, truncated, unindexed, corrupt, or an empty bag (no messages).
    """
    from rosbags.highlevel import AnyReader

    from prlp.bags.msgs import typestore

    path = Path(path)
    bag_format(path)
    if path.is_file() and path.stat().st_size == 0:
        raise BagError(located(path, "bag file is empty (0 bytes)"))
    try:
        reader = AnyReader([path], default_typestore=typestore(2))
        reader.open()
    except _rosbags_errors() as exc:
        if transient(exc):
            raise
        raise BagError(
            located(path, f"cannot open bag, truncated or corrupt ({_describe(exc)})")
        ) from exc
    try:
        if reader.message_count == 0:
            raise BagError(located(path, "bag is empty (no messages)"))
        yield reader
    finally:
        reader.close()


def topic_types(reader: Any) -> dict[str, str]:
    """Topic → message type of an open reader."""
    return {c.topic: c.msgtype for c in reader.connections}


def read_messages(
    reader: Any, bag: str | Path, topics: Iterable[str]
) -> Iterator[tuple[str, str, int, Any]]:
    """Deserialized messages of some topics in log-time order.

    Args:
        reader: Open ``AnyReader``.
        bag: The bag path (named in errors).
        topics: Topics to read.

    Yields:
        ``(topic, msgtype, log_time_ns, message)``.

    Raises:
        BagError: A chunk, record or message cannot be read or deserialized.
    """
    wanted = set(topics)
    conns = [c for c in reader.connections if c.topic in wanted]
    if not conns:
        return
    errors = _rosbags_errors()
    topic = None
    count = 0
    try:
        for conn, log_time, raw in reader.messages(connections=conns):
            topic = conn.topic
            message = reader.deserialize(raw, conn.msgtype)
            count += 1
            yield conn.topic, conn.msgtype, log_time, message
    except errors as exc:
        if transient(exc):
            raise
        after = f", reading {topic}" if topic else ""
        raise BagError(
            located(
                bag,
                f"corrupt chunk or message record (after {count} good message(s){after}): "
                f"{_describe(exc)}",
            )
        ) from exc


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag: what ``prlp bag info`` prints and what the manifest records.

    Attributes:
        path: The bag.
        format: ``ros1``, ``sqlite3`` or ``mcap``.
        start_ns: Earliest message log time (ns).
        duration_s: Span of the messages (s).
        topics: Topic → ``(message type, message count)``.
    """

    path: Path
    format: str
    start_ns: int
    duration_s: float
    topics: dict[str, tuple[str, int]]

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic → message count."""
        return {t: n for t, (_, n) in self.topics.items()}


def info_of(reader: Any, path: str | Path) -> BagInfo:
    """The :class:`BagInfo` of an open reader."""
    topics: dict[str, tuple[str, int]] = {}
    for conn in reader.connections:
        _, count = topics.get(conn.topic, (conn.msgtype, 0))
        topics[conn.topic] = (conn.msgtype, count + int(conn.msgcount))
    return BagInfo(
        path=Path(path),
        format=bag_format(path),
        start_ns=int(reader.start_time),
        duration_s=float(reader.duration) / 1e9,
        topics=dict(sorted(topics.items())),
    )


def bag_info(path: str | Path) -> BagInfo:
    """Open a bag and summarise it (topics, types, counts, duration)."""
    with open_bag(path) as reader:
        return info_of(reader, path)
