"""Output directories (``--out``): checked before the work starts, written atomically.

What ``--out`` may be: a path that does not exist yet (its parents are created), an empty
directory, or an *earlier result of the same command*. An earlier result is recognised by its
contents alone (no marker file, so results of earlier versions count): a directory whose
entries are all regular files (no symbolic link, no subdirectory) named among the files the
command writes (:data:`KINDS`), one of them the command's main file (``summary.json`` for
``run`` and ``replay``, ``gvg.json``, ``map.yaml``, ``sweep.json``). Anything else (a file, a
symbolic link, a directory that is not writable or holds other files, another command's
result) is refused with one line ``PATH: --out: why`` before any work is done.

Atomic outputs (:func:`staged`): the command writes into a new private directory beside
``--out`` (same parent, ``.NAME.tmp-XXXXXXXX``, made by :func:`tempfile.mkdtemp`, so nothing
in it predates the command and no write can follow a symbolic link planted there); when the
work is complete the directory is renamed to ``--out``. An earlier result there is first
renamed aside and removed only after the new one is in place, so it is replaced as a whole
(for an instant between the two renames ``--out`` does not exist; Linux has no portable
atomic exchange of two directories). A command that fails leaves ``--out`` untouched.

Where a failed run's partial output goes (its ``run.mcap`` replays up to the last complete
record): a command that raises moves its non-empty temporary directory to ``NAME.failed``
beside ``--out`` (replacing an earlier ``NAME.failed`` only if that too is a result of the
same command, else the temporary directory is left as it is). A run killed outright
(SIGKILL, power loss) cannot move anything: its log stays in ``.NAME.tmp-XXXXXXXX``.

``sweep`` is checked but not staged: its table is resumable and written row by row into
``--out`` itself (see :mod:`hsslam.eval.sweep`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from hsslam.errors import OutputError

#: Files each command writes into ``--out``: (main file, every name it may write).
KINDS: dict[str, tuple[str, frozenset[str]]] = {
    "run": (
        "summary.json",
        frozenset(
            {
                "summary.json",
                "associations.csv",
                "config.yaml",
                "run.mcap",
                "graph.g2o",
                "trajectory.tum",
                "trajectory_gt.tum",
                "map.png",
            }
        ),
    ),
    "gvg": ("gvg.json", frozenset({"gvg.json", "gvg.png"})),
    "world": ("map.yaml", frozenset({"map.yaml", "map.pgm"})),
    "sweep": (
        "sweep.json",
        frozenset(
            {"sweep.csv", "sweep.json", "config.yaml", "summary.csv", ".sweep.lock"}
            | {f"{f}.{s}" for f in ("success", "open_nodes", "travel") for s in ("png", "svg")}
        ),
    ),
}


def _fail(path: Path, why: str) -> OutputError:
    return OutputError(f"{str(path)[:120]}: --out: {why}")


def _foreign_entry(path: Path, kind: str, require_main: bool = True) -> str | None:
    """Why the directory ``path`` is not a result of ``kind`` (``None`` when it is one, or is
    empty)."""
    main, names = KINDS[kind]
    entries = list(os.scandir(path))
    if not entries:
        return None
    for entry in sorted(entries, key=lambda e: e.name):
        shown = entry.name[:40]
        if entry.is_symlink():
            return f"holds a symbolic link '{shown}'; refusing to write through it"
        if not entry.is_file(follow_symlinks=False):
            return f"holds '{shown}', which is not a regular file; not an hsslam {kind} result"
        if entry.name not in names:
            return f"holds '{shown}', which 'hsslam {kind}' does not write; not its result"
    if require_main and not any(e.name == main for e in entries):
        return f"holds no {main}: not a finished 'hsslam {kind}' result"
    return None


def check_out(path: Path, kind: str, *, not_in: Path | None = None) -> None:
    """Refuse ``path`` as ``--out`` of a ``kind`` command unless it is new, empty or an
    earlier result of the same kind (see the module docstring); ``not_in`` is a directory it
    must not be (``replay``: the directory of the log it reads).

    Raises
    ------
    OutputError
        ``PATH: --out: why``.
    """
    path = Path(path)
    if path.name in ("", ".", ".."):  # ".", "/", "a/..": no name to put a sibling beside
        raise _fail(path, "give the directory by its name (it is replaced as a whole)")
    if not_in is not None and path.exists() and path.resolve() == Path(not_in).resolve():
        raise _fail(path, "is the directory of the run log being replayed; choose another")
    if path.is_symlink():
        raise _fail(path, "is a symbolic link; give the directory itself")
    if path.exists():
        if not path.is_dir():
            raise _fail(path, "exists and is not a directory")
        # The mode bit too: a directory made read-only says "do not write here", even to root.
        if not os.access(path, os.W_OK | os.X_OK) or not path.stat().st_mode & stat.S_IWUSR:
            raise _fail(path, "is a directory that is not writable")
        try:
            why = _foreign_entry(path, kind)
        except OSError as exc:
            raise _fail(path, f"cannot be read ({exc.strerror})") from None
        if why is not None:
            raise _fail(path, why)
    parent = _existing_parent(path)
    if not parent.is_dir():
        raise _fail(path, f"its parent '{str(parent)[:80]}' is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK) or not parent.stat().st_mode & stat.S_IWUSR:
        raise _fail(path, f"its parent '{str(parent)[:80]}' is not writable")


def _existing_parent(path: Path) -> Path:
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    return parent


@contextlib.contextmanager
def staged(path: Path, kind: str, *, not_in: Path | None = None) -> Iterator[Path]:
    """Check ``path`` (:func:`check_out`), yield a fresh temporary directory beside it to
    write into, and rename it to ``path`` when the block completes (replacing an earlier
    result as a whole); on an exception keep a non-empty partial output as ``NAME.failed``
    (see the module docstring)."""
    path = Path(path)
    check_out(path, kind, not_in=not_in)
    path.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.absolute().parent))
    try:
        yield tmp
    except BaseException:
        _keep_failed(tmp, path, kind)
        raise
    try:
        _commit(tmp, path, kind)
    except OSError as exc:
        _keep_failed(tmp, path, kind)
        raise _fail(path, f"cannot be replaced ({exc.strerror})") from None


def _commit(tmp: Path, path: Path, kind: str) -> None:
    """Rename ``tmp`` to ``path``; an earlier result there goes aside first, then away."""
    os.chmod(tmp, _dir_mode())
    check_out(path, kind)  # it may have changed while the work ran
    old = None
    if path.exists():
        if any(path.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            os.rename(path, old / "result")
        else:
            path.rmdir()
    os.rename(tmp, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _keep_failed(tmp: Path, path: Path, kind: str) -> None:
    """Move a failed command's partial output to ``NAME.failed`` (or leave it in ``tmp``)."""
    try:
        if not any(tmp.iterdir()):
            tmp.rmdir()
            return
        failed = path.with_name(path.name + ".failed")
        if failed.is_symlink() or (failed.exists() and not failed.is_dir()):
            return
        if failed.exists():
            if _foreign_entry(failed, kind, require_main=False) is not None:
                return
            shutil.rmtree(failed)
        os.chmod(tmp, _dir_mode())
        os.rename(tmp, failed)
    except OSError:
        pass  # the partial output stays in tmp; the original error is the one to report


def _dir_mode() -> int:
    """The mode ``mkdir`` would give a new directory (``mkdtemp`` makes it 0700)."""
    mask = os.umask(0)
    os.umask(mask)
    return (stat.S_IRWXU | stat.S_IRWXG | stat.S_IRWXO) & ~mask


__all__ = ["KINDS", "check_out", "staged"]
