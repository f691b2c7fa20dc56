"""The cache folder: compiled libraries, derived Functions and protocol states that take
seconds to build, kept under a hash of what they depend on (``codegen``,
``plant.protocol``).

Every artifact is written atomically (a partial file, then ``os.replace``) and sealed
afterwards by a sidecar ``<name>.sha256`` with its size and SHA-256, also written
atomically. A reader uses an artifact only if it matches its seal (:func:`verified`), so a
truncated, emptied or overwritten file is built again instead of being loaded: loading a
truncated shared library maps pages past its end, which kills the process with SIGBUS.
A folder that cannot be written is replaced by a temporary folder for this process and
its children, with one warning line: an unwritable cache costs time, never results.
"""
from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

SEAL = ".sha256"
_ROOTS: dict[str, Path] = {}      # configured folder -> the folder used (itself or a fallback)


def configured() -> Path:
    """The folder asked for: ``HOCP_CACHE``, else ``$XDG_CACHE_HOME/hysteresis_ocp``."""
    root = os.environ.get("HOCP_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hysteresis_ocp")
    return Path(root)


def root() -> Path:
    """The cache folder to use: the configured one if it can be written (checked once per
    process), else a temporary folder, removed when this process ends."""
    want = configured()
    key = str(want)
    if key not in _ROOTS:
        _ROOTS[key] = want if _writable(want) else _fallback(want)
    return _ROOTS[key]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe-")
        os.close(fd)
        os.unlink(probe)
        return True
    except OSError:
        return False


def _fallback(want: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix="hocp-cache-"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    print(f"hocp: warning: cache folder {want} cannot be written; using {tmp} for this run "
          "(set HOCP_CACHE to a writable folder to keep compiled models)", file=sys.stderr)
    # processes started from here (hocp run's workers) use it too, without a warning of
    # their own; this process removes it at exit
    os.environ["HOCP_CACHE"] = str(tmp)
    _ROOTS[str(tmp)] = tmp
    return tmp


def _seal_path(path: Path) -> Path:
    return path.with_name(path.name + SEAL)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verified(path: str | Path) -> bool:
    """``path`` exists and matches the seal written with it (size, then SHA-256). A file
    without a seal (damaged, or of a version without seals) does not count."""
    path = Path(path)
    try:
        sha, size = _seal_path(path).read_text().split()
        return path.stat().st_size == int(size) and _digest(path) == sha
    except (OSError, ValueError):
        return False


def partial(path: str | Path) -> Path:
    """A name beside ``path``, this process's own, to write the artifact to before
    :func:`install` moves it in (its suffix kept: some writers go by it)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")


def install(written: str | Path, path: str | Path) -> None:
    """Move the complete file ``written`` (see :func:`partial`) to ``path`` and seal it.
    Raises OSError if the folder cannot be written (the partial file is removed)."""
    written, path = Path(written), Path(path)
    try:
        sha, size = _digest(written), written.stat().st_size
        os.replace(written, path)
        seal = _seal_path(path)
        tmp = partial(seal)
        tmp.write_text(f"{sha} {size}\n")
        os.replace(tmp, seal)
    finally:
        for leftover in (written, partial(_seal_path(path))):
            try:
                leftover.unlink()
            except OSError:
                pass
