"""Reading input files that may be hostile: regular files only, bounded sizes, strict UTF-8,
YAML through a safe loader that refuses aliases and reads YAML 1.2 numbers.

Every reader takes the :class:`~hsslam.errors.HSSLAMError` subclass to raise (``MapError``
for a map, ``ConfigError`` for a config, ...), so that the error names the kind of input and
the file, and the command line prints it as one line.

- **Regular files only.** A FIFO, a socket, a device or a directory given as an input is
  refused without blocking (it is opened ``O_NONBLOCK`` and checked with ``fstat`` before any
  read): a FIFO would wait for ever for a writer, ``/dev/zero`` never ends.
- **Bounded text.** A YAML file (a ``map.yaml``, a config) holds a few hundred bytes; one of
  more than :data:`MAX_TEXT_BYTES` is refused before it is read.
- **UTF-8.** Text that is not UTF-8 is refused with the offset of the first bad byte.
- **YAML aliases are refused.** An alias (``*name``) can expand a kilobyte into gigabytes (a
  "billion laughs" file); no map_server or hsslam file needs one, so :func:`load_yaml`
  refuses the first alias it meets, before anything is expanded. The loader is
  ``yaml.SafeLoader`` otherwise (plain data, no Python objects).
- **YAML 1.2 numbers.** PyYAML reads YAML 1.1, where ``2e0`` and ``1e308`` (no dot) are
  strings; ROS's yaml-cpp and every YAML 1.2 reader take them as floats, and so does
  :func:`load_yaml`.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import IO, Any

import yaml

from hsslam.errors import HSSLAMError

#: The largest text file :func:`read_text` reads (bytes): 1 MiB, a thousand times a config.
MAX_TEXT_BYTES: int = 1 << 20

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def _shown(path: str | Path) -> str:
    return str(path)[:120]


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def open_regular(path: str | Path, error: type[HSSLAMError], what: str = "file") -> IO[bytes]:
    """Open ``path`` for binary reading, refusing (without blocking) anything but a regular
    file.

    Parameters
    ----------
    path
        The file.
    error
        The :class:`HSSLAMError` subclass to raise.
    what
        What the file is, for the message (``"map yaml"``, ``"config file"``, ...).

    Raises
    ------
    HSSLAMError
        ``error``: ``PATH: WHAT not found``, ``PATH: cannot open (...)``, or ``PATH: WHAT is
        a FIFO, not a regular file; refusing to read it``.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error(f"{_shown(path)}: {what} not found") from None
    except OSError as exc:
        raise error(f"{_shown(path)}: cannot open {what} ({exc.strerror})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise error(
                f"{_shown(path)}: {what} is {_kind(mode)}, not a regular file; refusing to read it"
            )
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def is_regular_file(path: str | Path) -> bool:
    """Whether ``path`` is a regular file (following symbolic links), without opening it."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def read_text(
    path: str | Path,
    error: type[HSSLAMError],
    what: str = "file",
    max_bytes: int = MAX_TEXT_BYTES,
) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` bytes.

    Raises
    ------
    HSSLAMError
        ``error``, naming the file: not found, not a regular file (:func:`open_regular`),
        larger than ``max_bytes``, or not UTF-8 (with the first bad byte and its offset).
    """
    with open_regular(path, error, what) as f:
        size = os.fstat(f.fileno()).st_size
        data = f.read(max_bytes + 1) if size <= max_bytes else b""
    if size > max_bytes or len(data) > max_bytes:
        raise error(
            f"{_shown(path)}: {what} of {max(size, len(data))} bytes exceeds the limit of "
            f"{max_bytes} bytes; not a {what}"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = data[exc.start : exc.start + 1].hex()
        raise error(
            f"{_shown(path)}: {what} is not UTF-8 text (byte 0x{bad} at offset {exc.start})"
        ) from None


#: YAML 1.2 core schema floats: a dot *or* an exponent makes a float (``2e0``, ``1e308``).
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class SafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases and reads YAML 1.2 floats."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None,
                None,
                f"found alias '*{str(event.anchor)[:30]}'; YAML aliases are refused "
                "(they can expand without bound)",
                event.start_mark,
            )
        return super().compose_node(parent, index)


# Integers keep PyYAML's YAML 1.1 resolver, tried first; a plain scalar it does not take that
# matches the 1.2 float syntax is a float rather than a string.
SafeLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def load_yaml(path: str | Path, error: type[HSSLAMError], what: str = "file") -> Any:
    """Parse the YAML file ``path`` (:func:`read_text`, then :class:`SafeLoader`).

    Raises
    ------
    HSSLAMError
        ``error``: the :func:`read_text` errors, ``PATH: not valid YAML (why)`` (an alias
        among them), or nested too deep to parse.
    """
    text = read_text(path, error, what)
    try:
        return yaml.load(text, Loader=SafeLoader)  # a yaml.SafeLoader: plain data only
    except yaml.YAMLError as exc:
        first = str(exc).replace("\n", " ")
        if isinstance(exc, yaml.MarkedYAMLError) and exc.problem:
            mark = exc.problem_mark
            where = f" at line {mark.line + 1}" if mark is not None else ""
            first = f"{exc.problem}{where}"
        raise error(f"{_shown(path)}: not valid YAML ({first[:120]})") from None
    except RecursionError:
        raise error(f"{_shown(path)}: not valid YAML (nested too deep)") from None


__all__ = [
    "MAX_TEXT_BYTES",
    "SafeLoader",
    "is_regular_file",
    "load_yaml",
    "open_regular",
    "read_text",
]
