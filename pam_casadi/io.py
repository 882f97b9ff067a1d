"""Writing files without losing what the user had."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import PamError


def check_writable(path: Path | str, force: bool = False) -> Path:
    """Refuse to overwrite an existing file unless ``force``; make the parent folder."""
    path = Path(path)
    if path.exists() and not force:
        raise PamError(f"{path}: exists; not overwritten (pass --force to replace it)")
    if path.exists() and path.is_dir():
        raise PamError(f"{path}: is a folder, not a file")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def write_text_safely(path: Path | str, text: str, force: bool = False) -> Path:
    """Write ``text`` atomically (temporary file then rename), refusing to overwrite.

    A failure half-way leaves any earlier file untouched.
    """
    path = check_writable(path, force)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
