"""The one convention of every result object: ``to_dict()``, ``to_json(path=None)`` and, for
tabular results, ``to_frame()``.

* ``to_dict()`` returns plain Python data (dicts, lists, floats, strings): what the ``pam``
  command writes as JSON, in the same keys;
* ``to_json(path=None)`` returns that as JSON text and, given a path, also writes it there
  (refusing to overwrite an existing file unless ``force``);
* ``to_frame()`` returns a :class:`pandas.DataFrame` (pandas is the optional ``pandas``
  extra: ``pip install "pam-casadi[pandas]"``).

Non-finite floats become ``null`` in the JSON, numpy scalars and arrays plain numbers and
lists.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import PamError
from .io import write_text_safely

if TYPE_CHECKING:
    import pandas


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars and arrays turned into plain JSON types (NaN, inf: None)."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def data_frame(columns: Mapping[str, Sequence[Any] | np.ndarray]) -> pandas.DataFrame:
    """A :class:`pandas.DataFrame` of equal-length ``columns``, in their order.

    Raises
    ------
    PamError
        When pandas is not installed (it is the optional ``pandas`` extra).
    """
    try:
        import pandas
    except ImportError:
        raise PamError('to_frame() needs pandas: pip install "pam-casadi[pandas]"') from None
    return pandas.DataFrame({k: list(v) if not isinstance(v, np.ndarray) else v
                             for k, v in columns.items()})


class JsonResult:
    """Mixin of :meth:`to_json` for a result that defines :meth:`to_dict`."""

    def to_dict(self) -> dict[str, Any]:
        """The result as plain Python data (the ``pam`` command's JSON keys)."""
        raise NotImplementedError

    def to_json(self, path: Path | str | None = None, *, indent: int | None = 2,
                force: bool = False) -> str:
        """:meth:`to_dict` as JSON text, also written to ``path`` when one is given.

        Parameters
        ----------
        path : path-like, optional
            File to write (with a final newline); an existing file is kept unless
            ``force``.
        indent : int or None
            JSON indentation (None: one line).
        force : bool
            Replace an existing file at ``path``.

        Returns
        -------
        str
            The JSON text.
        """
        text = json.dumps(jsonable(self.to_dict()), indent=indent)
        if path is not None:
            write_text_safely(path, text + "\n", force=force)
        return text
