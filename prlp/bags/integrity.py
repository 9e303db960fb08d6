"""Integrity checks of bag bytes, before and while decoding.

* :func:`check_mcap`: the CRCs an mcap writer recorded (chunk ``uncompressed_crc``, the
  DataEnd ``data_section_crc``, the Footer ``summary_crc``; a CRC of 0 means "not recorded" and
  is skipped, as the mcap specification says) and the record structure.
* :func:`jpeg_problem`: the marker structure of a JPEG payload (libjpeg decodes a damaged
  entropy-coded segment with only a warning; flipped bytes there break the structure).

Each problem is a :class:`~prlp.errors.BagError` naming the bag, the file and the byte offset.
ROS 1 bags and sqlite3 databases record no checksums: their damage is caught by the decoder and
by the plausibility checks of :mod:`prlp.bags.stream` (finite, in-range points and poses,
monotonic stamps).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import BinaryIO

from prlp.errors import BagError, located

__all__ = ["MCAP_MAGIC", "check_integrity", "check_mcap", "jpeg_problem", "mcap_files"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_CHUNK, _DATA_END, _FOOTER = 0x06, 0x0F, 0x02
_BLOCK = 1 << 20


def mcap_files(path: str | Path) -> list[Path]:
    """The ``.mcap`` storage files of a bag (the file itself, or a ROS 2 folder's)."""
    path = Path(path)
    if path.is_file():
        return [path] if path.suffix == ".mcap" else []
    return sorted(p for p in path.glob("*.mcap") if p.is_file())


def check_integrity(path: str | Path, fmt: str) -> None:
    """Check the recorded checksums of a bag (mcap storage files; other formats have none).

    Raises:
        BagError: A checksum does not match or the record structure is broken.
    """
    if fmt == "mcap":
        for file in mcap_files(path):
            check_mcap(file, bag=path)


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    if compression == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[no-redef]
        return bytes(zstd.decompress(data))
    raise ValueError(f"unknown chunk compression {compression!r}")


class _Crc:
    """A file reader that keeps the CRC32 of every byte read so far."""

    def __init__(self, fh: BinaryIO) -> None:
        self.fh = fh
        self.crc = 0
        self.pos = 0

    def read(self, n: int) -> bytes:
        data = self.fh.read(n)
        self.crc = zlib.crc32(data, self.crc)
        self.pos += len(data)
        return data

    def skip(self, n: int) -> int:
        left = n
        while left > 0:
            block = self.read(min(left, _BLOCK))
            if not block:
                break
            left -= len(block)
        return n - left


def check_mcap(file: str | Path, bag: str | Path | None = None) -> None:
    """Check an mcap file's magic, record structure and every CRC its writer recorded.

    Args:
        file: The ``.mcap`` file.
        bag: The bag named in errors (default: the file).

    Raises:
        BagError: Bad magic, a record overrunning the file, or a CRC mismatch.
    """
    file = Path(file)
    where = bag if bag is not None else file
    size = file.stat().st_size

    def fail(problem: str) -> BagError:
        return BagError(located(where, f"truncated or corrupt mcap file {file.name}: {problem}"))

    if size < 2 * len(MCAP_MAGIC):
        raise fail(f"{size} bytes, too short for an mcap file")
    with file.open("rb") as fh:
        reader = _Crc(fh)
        if reader.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise fail("no mcap magic at byte 0")
        while True:
            start, crc_before = reader.pos, reader.crc
            head = reader.read(9)
            if len(head) < 9:
                raise fail(f"record header at byte {start} cut short (no footer)")
            op, length = head[0], struct.unpack_from("<Q", head, 1)[0]
            if start + 9 + length > size:
                raise fail(f"record 0x{op:02x} at byte {start} overruns the file")
            if op == _CHUNK:
                _check_chunk(reader.read(length), start, fail)
            elif op == _DATA_END:
                body = reader.read(length)
                recorded = struct.unpack_from("<I", body, 0)[0] if length >= 4 else 0
                if recorded and recorded != crc_before:
                    raise fail(
                        f"data section fails its CRC (recorded 0x{recorded:08x}, "
                        f"computed 0x{crc_before:08x})"
                    )
            elif op == _FOOTER:
                body = reader.read(length)
                if length >= 20:
                    summary_start, _, recorded = struct.unpack_from("<QQI", body, 0)
                    if recorded:
                        _check_summary(file, summary_start, start, recorded, fail)
                break
            else:
                if reader.skip(length) != length:
                    raise fail(f"record 0x{op:02x} at byte {start} cut short")
        if reader.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise fail("no mcap magic after the footer")


def _check_chunk(body: bytes, start: int, fail) -> None:  # type: ignore[no-untyped-def]
    if len(body) < 8 * 3 + 4 + 4:
        raise fail(f"chunk at byte {start} is too short")
    _, _, uncompressed_size, recorded = struct.unpack_from("<QQQI", body, 0)
    pos = 28
    (name_len,) = struct.unpack_from("<I", body, pos)
    pos += 4
    if pos + name_len + 8 > len(body):
        raise fail(f"chunk at byte {start} has a corrupt header")
    compression = body[pos : pos + name_len].decode("utf-8", errors="replace")
    pos += name_len
    (records_len,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    if pos + records_len > len(body):
        raise fail(f"chunk at byte {start} holds more bytes than its record")
    if not recorded:
        return  # the writer recorded no CRC
    try:
        records = _decompress(body[pos : pos + records_len], compression, uncompressed_size)
    except Exception as exc:  # lz4/zstd raise their own error types
        raise fail(f"corrupt chunk at byte {start}: cannot decompress ({exc})") from exc
    computed = zlib.crc32(records)
    if len(records) != uncompressed_size or computed != recorded:
        raise fail(
            f"corrupt chunk at byte {start}: CRC mismatch "
            f"(recorded 0x{recorded:08x}, computed 0x{computed:08x})"
        )


def _check_summary(file: Path, summary_start: int, footer: int, recorded: int, fail) -> None:  # type: ignore[no-untyped-def]
    """Summary CRC: from the summary start through the footer's summary_offset_start field."""
    begin = summary_start if summary_start else footer
    end = footer + 1 + 8 + 8 + 8
    with file.open("rb") as fh:
        fh.seek(begin)
        computed = zlib.crc32(fh.read(end - begin))
    if computed != recorded:
        raise fail(
            f"summary section fails its CRC (recorded 0x{recorded:08x}, computed 0x{computed:08x})"
        )


_SEGMENTS = {*range(0xC0, 0xD0), 0xDB, 0xDC, 0xDD, 0xDE, 0xDF, *range(0xE0, 0xF0), 0xFE}
_SEGMENTS.discard(0xC8)


def jpeg_problem(data: bytes) -> str | None:
    """What is wrong with a JPEG payload's marker structure (None: it is well formed).

    Checks the start/end markers, every segment's length, and the entropy-coded data after each
    start of scan (only stuffed ``FF 00``, restart markers ``FF D0..D7`` in sequence, or a next
    marker). Damage is found when it breaks that structure: 2,000 random bytes almost surely
    do (about 8 of them are ``FF``); a handful of flipped bytes inside the entropy-coded data
    may not, and then decode to a wrong but well-formed image.
    """
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return "no JPEG start-of-image marker"
    pos = 2
    while pos < n:
        if data[pos] != 0xFF:
            return f"expected a marker at byte {pos}, found 0x{data[pos]:02x}"
        while pos < n and data[pos] == 0xFF:  # fill bytes
            pos += 1
        if pos >= n:
            break
        marker = data[pos]
        pos += 1
        if marker == 0xD9:
            rest = data[pos:]  # padding or an appended image may follow; entropy data may not
            if len(rest) > 16 and not rest.startswith(b"\xff\xd8") and rest.strip(b"\x00\xff"):
                return f"end-of-image marker at byte {pos - 2} with {len(rest)} bytes after it"
            return None
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            continue
        if marker not in _SEGMENTS and marker != 0xDA:
            return f"invalid marker 0xff{marker:02x} at byte {pos - 2}"
        if pos + 2 > n:
            break
        (length,) = struct.unpack_from(">H", data, pos)
        if length < 2 or pos + length > n:
            return f"segment 0xff{marker:02x} at byte {pos - 2} overruns the image"
        pos += length
        if marker != 0xDA:
            continue
        # entropy-coded data: runs to the next marker that is not stuffing or a restart;
        # restart markers must count RST0..RST7 in turn
        restart = 0xD0
        while True:
            nxt = data.find(b"\xff", pos)
            if nxt < 0 or nxt + 1 >= n:
                return "entropy-coded data runs to the end (no end-of-image marker)"
            follower = data[nxt + 1]
            if 0xD0 <= follower <= 0xD7:
                if follower != restart:
                    return f"restart marker 0xff{follower:02x} out of sequence at byte {nxt}"
                restart = 0xD0 + (follower - 0xD0 + 1) % 8
            if follower == 0x00 or 0xD0 <= follower <= 0xD7 or follower == 0xFF:
                pos = nxt + (1 if follower == 0xFF else 2)
                continue
            pos = nxt
            break
    return "no JPEG end-of-image marker"
