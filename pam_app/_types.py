"""Type aliases of the jobs package (annotations only)."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeAlias

#: Where a job writes its results (tables, summaries, the files written): ``print`` for the
#: command line; None writes nothing.
Echo: TypeAlias = Callable[[str], object]
#: A JSON-like record (a fleet task or result, a diagnosis, a summary).
Record: TypeAlias = dict[str, Any]
