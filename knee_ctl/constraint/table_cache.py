"""The mesh tables' cache on disk (docs/mesh.md, docs/safety.md). A file there was written by
another process, perhaps by someone else: it is used only once it is proven this user's.

- The folder is this user's and writable by no one else (else the run is refused); it is made
  with mode 0700 and opened once, and every later step names files relative to that handle.
- The key is 32 random bytes (``secrets``) in ``key/hmac.key`` under the folder: the file
  mode 0600, its folder 0700, both this user's, created with O_CREAT|O_EXCL|O_NOFOLLOW and
  linked into place whole. A key that is a link, another's, or open to others is refused.
- A table is ``MAGIC``, its HMAC-SHA256 under that key, then its bytes (header and arrays):
  opened with O_NOFOLLOW (a symbolic link is never followed, in or out of the folder),
  fstat'ed (a regular file of this user's, writable by no one else, with one link, of a size
  its grid allows), and its HMAC checked before any of it is parsed.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import hmac
import logging
import os
import secrets
import stat
from pathlib import Path
from types import TracebackType

from knee_ctl.constraint.polar_table import GeometryError

log = logging.getLogger(__name__)

MAGIC = b"knee-ctl mesh table, HMAC-SHA256\n"
KEY_DIR = "key"
KEY_FILE = "hmac.key"
KEY_BYTES = 32
TAG_BYTES = 32
_READ = os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK  # a planted FIFO must not hang the open
_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC

#: Every warning this process gave about a table, for the run's summary (a child's stderr is
#: shown only when it fails).
WARNINGS: list[str] = []


class CacheRefused(GeometryError):
    """The cache folder or its key cannot be trusted: the run is refused, in one line naming the file and the fix."""


class Untrusted(Exception):
    """A cached table not to use (it is rebuilt); the message says what was found."""


def warn(message: str) -> None:
    """One line on stderr, as the project's processes warn, and kept for the summary."""
    WARNINGS.append(message)
    log.warning("%s", message)


def _mode(st: os.stat_result) -> str:
    return f"mode {stat.S_IMODE(st.st_mode):04o}"


def _check_folder(fd: int, path: Path) -> None:
    st = os.fstat(fd)
    if st.st_uid != os.geteuid():
        raise CacheRefused(f"mesh table cache {path}: owned by uid {st.st_uid}, not by this user (uid {os.geteuid()}); set KNEE_CTL_CACHE_DIR to a folder of your own")
    if st.st_mode & 0o022:
        raise CacheRefused(f"mesh table cache {path}: writable by group or others ({_mode(st)}); run `chmod go-w {path}` or set KNEE_CTL_CACHE_DIR to a private folder")


def _key(folder_fd: int, folder: Path) -> bytes:
    """This user's key, made on first use."""
    kdir = folder / KEY_DIR
    with contextlib.suppress(FileExistsError):
        os.mkdir(KEY_DIR, 0o700, dir_fd=folder_fd)
    try:
        kfd = os.open(KEY_DIR, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=folder_fd)
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.ENOTDIR):
            raise CacheRefused(f"mesh table key folder {kdir}: not a folder (a symbolic link or a file); remove it (a new key is made and the tables rebuilt)") from None
        raise
    try:
        st = os.fstat(kfd)
        if st.st_uid != os.geteuid() or st.st_mode & 0o077:
            raise CacheRefused(
                f"mesh table key folder {kdir}: must be this user's alone ({_mode(st)}, uid {st.st_uid}); run `chmod 700 {kdir}`, or remove it (a new key is made and the tables rebuilt)"
            )
        return _read_key(kfd, kdir / KEY_FILE)
    finally:
        os.close(kfd)


def _read_key(kfd: int, path: Path) -> bytes:
    for _ in range(2):
        try:
            fd = os.open(KEY_FILE, _READ, dir_fd=kfd)
        except FileNotFoundError:
            _make_key(kfd)
            continue
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise CacheRefused(f"mesh table key {path}: a symbolic link; remove it (a new key is made and the tables rebuilt)") from None
            raise
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise CacheRefused(f"mesh table key {path}: not a regular file; remove it (a new key is made and the tables rebuilt)")
            if st.st_uid != os.geteuid():
                raise CacheRefused(f"mesh table key {path}: owned by uid {st.st_uid}, not by this user; remove it (a new key is made and the tables rebuilt)")
            if st.st_mode & 0o077:
                raise CacheRefused(f"mesh table key {path}: readable or writable by others ({_mode(st)}), so it may be known; remove it (a new key is made and the tables rebuilt)")
            key = f.read(KEY_BYTES + 1)
        if len(key) != KEY_BYTES:
            raise CacheRefused(f"mesh table key {path}: {len(key)} bytes, not a key of {KEY_BYTES}; remove it (a new key is made and the tables rebuilt)")
        return key
    raise CacheRefused(f"mesh table key {path}: vanished as it was made; run again")


def _make_key(kfd: int) -> None:
    """32 random bytes, written whole under a private name and then linked into place: a
    process that reads the key never sees half of one, and two that start at once share the
    first one linked."""
    tmp = f".{KEY_FILE}.{secrets.token_hex(8)}"
    fd = os.open(tmp, _CREATE, 0o600, dir_fd=kfd)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(secrets.token_bytes(KEY_BYTES))
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(FileExistsError):  # another process linked its key first: that one is read
            os.link(tmp, KEY_FILE, src_dir_fd=kfd, dst_dir_fd=kfd, follow_symlinks=False)
    finally:
        os.unlink(tmp, dir_fd=kfd)


class TableCache:
    """The open cache: `read` a table's authenticated bytes, `write` them signed. Use as a
    context manager (it holds the folder open)."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            _check_folder(self._fd, folder)
            self._key = _key(self._fd, folder)
        except BaseException:
            os.close(self._fd)
            raise

    def __enter__(self) -> TableCache:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        os.close(self._fd)

    def _tag(self, payload: bytes | memoryview) -> bytes:
        mac = hmac.new(self._key, MAGIC, hashlib.sha256)
        mac.update(payload)
        return mac.digest()

    def read(self, name: str, max_bytes: int) -> memoryview | None:
        """The bytes of table `name` once proven this user's, None if there is none; raises
        Untrusted, saying why, for a file not to use."""
        try:
            fd = os.open(name, _READ, dir_fd=self._fd)
        except FileNotFoundError:
            return None
        except OSError as e:
            if e.errno == errno.ELOOP:
                try:
                    to = os.readlink(name, dir_fd=self._fd)
                except OSError:
                    to = "?"
                raise Untrusted(f"a symbolic link (to {to}), not a file of the cache") from None
            raise Untrusted(f"cannot be read ({e.strerror})") from None
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise Untrusted("not a regular file")
            if st.st_uid != os.geteuid():
                raise Untrusted(f"owned by uid {st.st_uid}, not by this user")
            if st.st_mode & 0o022:
                raise Untrusted(f"writable by group or others ({_mode(st)})")
            if st.st_nlink != 1:
                raise Untrusted(f"{st.st_nlink} hard links to it (a file linked in from elsewhere)")
            limit = len(MAGIC) + TAG_BYTES + max_bytes
            if st.st_size > limit:
                raise Untrusted(f"{st.st_size:,} bytes, more than a table of this grid can be ({limit:,})")
            data = f.read(limit + 1)
        head = len(MAGIC) + TAG_BYTES
        if len(data) < head or not data.startswith(MAGIC):
            raise Untrusted("it carries no HMAC (not a signed table)")
        payload = memoryview(data)[head:]  # not a copy of the table
        if not hmac.compare_digest(data[len(MAGIC) : head], self._tag(payload)):
            raise Untrusted("it fails authentication (its HMAC-SHA256 was not made with this user's key over these bytes)")
        return payload

    def write(self, name: str, payload: bytes, signed: bool = True) -> None:
        """`payload` signed, under a private temporary name, then renamed over `name`: a reader
        sees the old file or the new one whole, and a link at `name` is replaced, not followed.
        Unsigned (`signed=False`): the bytes alone, for a reader that is handed them fresh (the
        rig's grid file, written at every run from a verified copy), never read back here."""
        tmp = f".{name}.{secrets.token_hex(8)}.tmp"
        fd = os.open(tmp, _CREATE, 0o600, dir_fd=self._fd)
        try:
            with os.fdopen(fd, "wb") as f:
                if signed:
                    f.write(MAGIC + self._tag(payload))
                f.write(payload)
            os.replace(tmp, name, src_dir_fd=self._fd, dst_dir_fd=self._fd)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp, dir_fd=self._fd)
            raise
