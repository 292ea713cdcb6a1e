"""Rewrite a run log with zstd-compressed chunks (how ``data/small_run/run.mcap`` was made).

``hsslam run`` writes its log unchunked; the records are JSON with many noisy floats, which
zstd shrinks about 3x. The header (world reference, robot, seed, config), the start
observation and every traversal with its ground truth are copied unchanged, so a replay of
the copy is a replay of the original.

Usage: ``python data/compress_log.py SRC.mcap DST.mcap``
"""

from __future__ import annotations

import sys
from pathlib import Path

from hsslam.errors import LogError
from hsslam.logs import RunLogWriter, read_run_log


def compress_log(src: Path, dst: Path) -> int:
    """Copy the complete log ``src`` to ``dst`` with zstd chunks; return the traversals copied."""
    log = read_run_log(src)
    if log.header is None or log.start is None or log.truncated:
        raise LogError(f"{src}: not a complete run log ({log.message or 'no header or start'})")
    with RunLogWriter(dst, log.header, compression="zstd") as out:
        out.write_start(log.start)
        for t in log.traversals:
            out.write_traversal(t)
    return len(log.traversals)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python data/compress_log.py SRC.mcap DST.mcap")
    n = compress_log(Path(sys.argv[1]), Path(sys.argv[2]))
    print(f"wrote {sys.argv[2]} ({n} traversals, zstd)")
